"""What goes into the generated docs (`experiments.docs_results`): the paired timing-aware studies
and the step-level tables of issue 17, each with its stored results folder and its formatter."""

from __future__ import annotations

from experiments.centroidal_terms import table as centroidal_table
from experiments.docs_timing_tables import (
    angular_table,
    budget_table,
    filtration_table,
    landing_pilot_table,
    landing_table,
    swing_table,
    touchdown_study_table,
    touchdown_table,
)
from experiments.state_error import table as state_error_table
from experiments.state_study import table as state_table

STUDIES = (  # the paired timing-aware studies: (results/timing_aware/ folder, arm, cells)
    ("study", "aware_through", "the issue's cells"),
    ("study_005", "aware_through", "dmax 0.05"),
    ("study_compensate", "aware_compensate", "the issue's cells and two at dmax 0.05"),
    ("study_replan", "aware_replan", "dmax 0.2, and the ankle strategy at 0.3"),
    ("study_landing", "aware_landing", "the issue's cells"),
    ("study_ontime", "aware_ontime", "the issue's cells"),
    ("study_ontime_005", "aware_ontime", "dmax 0.05"),
    ("study_alip_005", "aware_alip", "dmax 0.05"),
    ("study_alip", "aware_alip", "heavy legs at dmax 0.2 and 0.3"),
    ("study_centroidal_005", "aware_centroidal", "dmax 0.05, alpha 0.99"),
    ("study_centroidal", "aware_centroidal", "the issue's cells (dmax 0.2 and 0.3)"),
)
LOW = (  # dmax 0.05 lines
    ("study_005", "aware_through"),
    ("study_ontime_005", "aware_ontime"),
    ("study_alip_005", "aware_alip"),
    ("study_centroidal_005", "aware_centroidal"),
)
# studies with a README line of targets met
LINED = (
    "study_compensate", "study_replan", "study_landing", "study_ontime", "study_alip",
    "study_centroidal",
)  # fmt: skip
TIMING_TABLES = (  # results/timing_aware/ folder, its CSV, the section title, the table
    (
        "filtration",
        "filtration.csv",
        "The timing-aware arm's statistics by filtration (issue 17; {link})",
        filtration_table,
    ),
    (
        "swing_replan",
        "swing.csv",
        "The swing path moved at once against re-planned (issue 17; {link})",
        swing_table,
    ),
    (
        "landing",
        "landing.csv",
        "Where the swing foot lands: h_hat at the commanded footstep against the predicted "
        "landing (issue 17; {link})",
        landing_table,
    ),
    (
        "landing",
        "landing_pilots.csv",
        "Pilots: the swing made to land where the filter asks (unsafe / falls, McNemar p against "
        "`aware_compensate`; issue 17; {link})",
        landing_pilot_table,
    ),
    (
        "touchdown_timing",
        "touchdown.csv",
        "When the foot lands against when the last decision planned it (issue 17; {link})",
        touchdown_table,
    ),
    (
        "touchdown_study",
        "touchdown_study.csv",
        "The certificate with the touchdown-time model: h_hat at the planned against the "
        "predicted touchdown (issue 17; {link})",
        touchdown_study_table,
    ),
    (
        "angular_momentum",
        "angular_momentum.csv",
        "The residual's part from the robot's angular momentum about the COM (issue 17; {link})",
        angular_table,
    ),
    (
        "centroidal_terms",
        "centroidal_terms.csv",
        "The residual by the LIP's assumptions: the centre of pressure, the COM height, the "
        "vertical force and the angular momentum (issue 17; {link})",
        centroidal_table,
    ),
    (
        "centroidal_terms/dmax_005",
        "centroidal_terms.csv",
        "The same at dmax 0.05 (issue 17; {link})",
        centroidal_table,
    ),
    (
        "centroidal_terms/dmax_03",
        "centroidal_terms.csv",
        "The same at dmax 0.3 (issue 17; {link})",
        centroidal_table,
    ),
    (
        "state_study",
        "state_study.csv",
        "The timing-aware arm on the ALIP state against the COM velocity's, paired (issue 17; "
        "{link})",
        state_table,
    ),
    (
        "state_error",
        "state_error.csv",
        "The model's per-state error at the audited states of `aware_centroidal`: what decides "
        "the audit and the certified bound (issue 17; {link})",
        state_error_table,
    ),
    (
        "noise_budget",
        "budget.csv",
        "Where the timing-aware arm's residual comes from ({link})",
        budget_table,
    ),
)

"""Damaged and incomplete run folders, mistaken resumes and reruns: each refused with one line on
stderr naming the file and the repair, nothing changed (faults during a run: tests/test_faults.py).
"""

import json

import pytest
from short_run import RUN, copy_run, run_cli, run_main, strip_timing

from testbed.runner.run_folder import read_trials

# --------------------------------------------------------------------------------------------------
# Damaged and incomplete files, mistaken resumes: refused with one line, nothing changed.


def _damage_line(run, text, number=None):
    lines = (run / "trials.jsonl").read_text().splitlines()
    if number is None:
        lines.append(text)
    else:
        lines[number - 1] = text
    (run / "trials.jsonl").write_text("\n".join(lines) + "\n")
    return len(lines) if number is None else number


@pytest.mark.parametrize(
    "damage, words",
    [
        (
            lambda run: _damage_line(run, '{"trial": 2}'),
            ["lacks the fields outcome", "delete that line"],
        ),
        (
            lambda run: _damage_line(run, '{"trial": 1, "outco', 2),
            ["unreadable trial record", "delete that line"],
        ),
        (
            lambda run: _damage_line(run, '{"trial": -4, "outcome": "safe"}', 1),
            ["bad trial index", "delete that line"],
        ),
        (lambda run: _meta(run, '{"seed": 3, "n_tr'), ["trials.run.json is unreadable"]),
        (lambda run: _meta(run, '{"seed": 3}'), ["trials.run.json is incomplete"]),
        (lambda run: _meta(run, "[]"), ["trials.run.json is incomplete"]),
        (lambda run: (run / "trials.run.json").unlink(), ["holds no run", "--out"]),
    ],
)
def test_damaged_files_are_refused_with_the_file_and_a_repair(
    reference, tmp_path, capsys, damage, words
):
    run = copy_run(reference, tmp_path)
    number = damage(run)
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    code, err = run_main([*RUN, "--no-video", "--out", str(run), "--resume"], capsys)
    assert code == 2 and len(err.splitlines()) == 1 and err.startswith("error: "), err
    assert all(w in err for w in words), err
    if isinstance(number, int):
        assert f"trials.jsonl:{number}:" in err
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before
    if isinstance(number, int) and number == len((run / "trials.jsonl").read_text().splitlines()):
        _damage_line_delete(run, number)  # the repair the message names: delete that line, resume
        res = run_cli([*RUN, "--no-video", "--out", str(run), "--resume"])
        assert (
            res.returncode == 0 and strip_timing(read_trials(run / "trials.jsonl")) == reference[1]
        ), res.stderr


def _meta(run, text):
    (run / "trials.run.json").write_text(text)


def _damage_line_delete(run, number):
    lines = (run / "trials.jsonl").read_text().splitlines()
    del lines[number - 1]
    (run / "trials.jsonl").write_text("\n".join(lines) + "\n")


def test_resume_never_drops_stored_trials(reference, tmp_path, capsys):
    run = copy_run(reference, tmp_path)
    before = {p.name: p.read_bytes() for p in run.iterdir()}
    code, err = run_main(
        [*RUN[:2], "--trials", "2", *RUN[4:], "--no-video", "--out", str(run), "--resume"], capsys
    )
    assert code == 2 and len(err.splitlines()) == 1 and "a resume keeps every stored trial" in err
    assert "--trials 3 or more" in err
    assert {p.name: p.read_bytes() for p in run.iterdir()} == before


def test_resume_of_a_missing_or_empty_folder_is_refused(tmp_path, capsys):
    code, err = run_main([*RUN, "--no-video", "--out", str(tmp_path / "typo"), "--resume"], capsys)
    assert code == 2 and "no run folder" in err and not (tmp_path / "typo").exists()
    (tmp_path / "empty").mkdir()
    code, err = run_main([*RUN, "--no-video", "--out", str(tmp_path / "empty"), "--resume"], capsys)
    assert code == 2 and "holds no run" in err and list((tmp_path / "empty").iterdir()) == []


def test_rerun_into_a_run_names_the_cli_options(reference, tmp_path, capsys):
    run = copy_run(reference, tmp_path)
    code, err = run_main([*RUN, "--no-video", "--out", str(run)], capsys)
    assert code == 2 and "--resume" in err and "--overwrite" in err and "resume=True" not in err


@pytest.mark.slow
def test_overwrite_leaves_nothing_of_the_old_run(tmp_path):
    out = tmp_path / "run"
    assert run_cli([*RUN, "--no-video", "--out", str(out)]).returncode == 0
    (out / "video.mp4").write_bytes(b"the old run's video")  # as if the old run had rendered one
    res = run_cli([*RUN, "--no-video", "--dmax", "0.2", "--overwrite", "--out", str(out)])
    assert res.returncode == 0, res.stderr[-2000:]
    assert not (out / "video.mp4").exists()  # it showed the old run
    assert json.loads((out / "results.json").read_text())["dmax"] == 0.2

"""A full-body study: one trial, its comparison with the reduced-order model, the results table, the
plots."""

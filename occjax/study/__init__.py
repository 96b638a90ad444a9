"""Studies of the estimation chain: error propagation (Monte Carlo / first order / CRLB), the
paper's figures re-made, the f-depth degeneracy, posterior shape, coverage and the channel.

Entry point: :func:`occjax.study.run.run_study` (CLI ``occjax study --out DIR [--quick]``)."""

STUDIES = {
    "propagation": "error propagation: Monte Carlo vs first order vs CRLB over noise, distance, tilt, ...",
    "paper": "the paper's Figs. 29, 32 and 33 re-made (ranging and localisation errors)",
    "degeneracy": "the focal length / depth degeneracy vs camera roll",
    "shape": "emcee posterior vs Laplace vs CRLB (sigma ratio, skewness, kurtosis)",
    "coverage": "coverage of the Laplace and emcee intervals",
    "channel": "the optical channel and data rate (eq. 26-37, Figs. 17, 18, 20)",
}
"""The studies ``occjax study`` runs, in order, with what each makes (cheap to import: the CLI
lists them in its help)."""

"""Studies of the estimation chain: error propagation (Monte Carlo / first order / CRLB), the
paper's figures re-made, the f-depth degeneracy, posterior shape, coverage and the channel.

Entry point: :func:`occjax.study.run.run_study` (CLI ``occjax study --out DIR [--quick]``)."""

# name -> what it makes (the CLI lists these without importing JAX)
STUDIES = {
    "propagation": "Monte Carlo vs first order vs CRLB over 8 sweeps (propagation.png)",
    "paper": "the paper's Figs. 29, 32, 33 re-made (paper pipeline vs joint solver, emcee weights)",
    "degeneracy": "the focal-length / depth degeneracy vs camera tilt (degeneracy.png)",
    "shape": "emcee vs Laplace vs CRLB posterior shape (posterior_shape.png)",
    "coverage": "coverage of the Laplace and emcee intervals (coverage.csv)",
    "channel": "SNR / SINR / data rate, eq. 26-37 (Figs. 17, 18, 20) and the decoder's symbol error rate",
}

"""Studies of the estimation chain: error propagation (Monte Carlo / first order / CRLB), the
paper's figures re-made, the f-depth degeneracy, posterior shape, coverage and the channel.

Entry point: :func:`occjax.study.run.run_study` (CLI ``occjax study --out DIR [--quick]``)."""

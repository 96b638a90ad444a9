"""Reference implementations for tests and studies, independent of the pipeline they check.

:mod:`occjax.testing.stripes` renders rolling-shutter LED frames by numerical quadrature, without
sharing code with :mod:`occjax.sim` or :mod:`occjax.decode` (the decoder tests and the decode and
row-time studies use it); :mod:`occjax.testing.lens_scene` makes a phone-like distorted scene with
OpenCV (the distortion tests and ``scripts/geometry_distortion.py``);
:mod:`occjax.testing.sim_truth` turns the simulator's truth into solver observations (the
recording-model tests: data with known truth, without the decoder). Nothing in the pipeline
imports this package.
"""

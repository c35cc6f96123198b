"""Calibration: fit parameters to measurements (``netdsl fit``) and evaluate a PEtab problem
(``netdsl simulate PROBLEM.yaml``).

Modules, in the order data flows:
- ``scales``: parameter scales (lin, log, log10) and their derivatives.
- ``likelihood``: PEtab's noise models (normal, laplace on lin/log/log10) with derivatives.
- ``objective``: the interface every objective offers the optimiser (value, gradient,
  Fisher information, rebuilt by pickling in a Dask worker).
- ``petab``: a PEtab v1 problem read and checked into an objective of a well-mixed network,
  with gradients from forward sensitivities (``netdsl.chemistry.forward``).
- ``scene``: scene parameters fitted to measured quantities of finite-element runs.
- ``optimize``: multi-start local optimisation with pyPESTO (fides, L-BFGS-B) on Dask, profile
  likelihoods, and the result tables and plots.
"""

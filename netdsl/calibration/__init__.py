"""Calibration: fit parameters to measurements (``netdsl fit``) and evaluate a PEtab problem
(``netdsl simulate PROBLEM.yaml``).

Modules, in the order data flows:
- ``scales``: parameter scales (lin, log, log10) and their derivatives.
- ``likelihood``: PEtab's noise models (normal, laplace on lin/log/log10) with derivatives.
- ``objective``: the interface every objective offers the optimiser (value, gradient,
  Fisher information, simulation table; rebuilt by pickling in a Dask worker).
- A PEtab v1 problem of a well-mixed network: ``petab_problem`` reads and checks the files,
  ``petab_model`` compiles the network and the observable and noise formulae,
  ``petab_mapping`` maps the tables to arrays per condition, ``petab_priors`` the priors,
  ``petab_build`` holds it all, ``petab_simulation`` simulates the conditions with forward
  sensitivities (``netdsl.chemistry.forward``), ``petab_objective`` is the objective,
  ``petab_simulate`` writes ``netdsl simulate PROBLEM.yaml``; ``petab`` the entry points.
- ``scene_file`` and ``scene``: scene parameters fitted to measured quantities of
  finite-element runs, gradients by finite differences of whole runs on Dask.
- ``engine``, ``optimize`` and ``report``: multi-start local optimisation with pyPESTO (fides,
  L-BFGS-B) on Dask, Wald and profile-likelihood intervals, the result files and plots.
"""

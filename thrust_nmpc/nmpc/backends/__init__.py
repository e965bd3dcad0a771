"""The built-in solve paths (see :mod:`thrust_nmpc.nmpc.registry`): ``rebuild``, ``pyomo_persistent``,
``pynumero`` (persistent cyipopt) and ``casadi`` (compiled; also the ``SolverFactory`` plugins
``casadi_ipopt``/``casadi_fatrop``, registered by importing this package), and ``options`` (the
check of user solver options that every backend runs when it is built).  The others are imported
when first used."""

from . import casadi  # noqa: F401  (SolverFactory.register of casadi_ipopt, casadi_fatrop)

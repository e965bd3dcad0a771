"""The built-in solve paths (see :mod:`thrust_nmpc.nmpc.registry`): ``rebuild``, ``pyomo_persistent``,
``pynumero`` (persistent cyipopt), ``casadi`` (compiled; also the ``SolverFactory`` plugins
``casadi_ipopt``/``casadi_fatrop``) and ``casadi_sqp`` (SQP with HPIPM, converged or real-time;
also the ``SolverFactory`` plugin ``casadi_sqp``); the plugins are registered by importing this
package.  ``options`` is the check of user solver options that every backend runs when it is
built.  The others are imported when first used."""

from . import casadi  # noqa: F401  (SolverFactory.register of casadi_ipopt, casadi_fatrop)
from . import casadi_sqp  # noqa: F401  (SolverFactory.register of casadi_sqp)

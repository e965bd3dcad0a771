"""The built-in solve paths, one concept per module; which solver runs which path is said once, by
each solver's entry in :mod:`thrust_nmpc.nmpc.registry`.

Solve paths: :mod:`.rebuild` (a new Pyomo model every step, any ``SolverFactory`` solver),
:mod:`.pyomo_persistent` (one Pyomo model, any ``SolverFactory`` solver), :mod:`.pynumero`
(persistent cyipopt), :mod:`.casadi` (compiled: ``casadi_ipopt``, ``casadi_fatrop``),
:mod:`.casadi_sqp` (the converged SQP with HPIPM) and :mod:`.casadi_rti` (its real-time iteration).
Their parts: :mod:`.casadi_nlp` (Pyomo -> CasADi), :mod:`.compiled_nlp` (a CasADi solver on it),
:mod:`.fastcall` (CasADi Functions through buffers), :mod:`.interruptible` (Ctrl-C around C solves),
:mod:`.stagewise_sqp` (the direct HPIPM SQP), :mod:`.kkt` (the SQP's convergence check),
:mod:`.hpipm` (HPIPM through ctypes).  Per solver library: its statuses and option checks
(:mod:`.ipopt`, :mod:`.fatrop`, :mod:`.ripopt`, :mod:`.sqp_options`; shared pieces in
:mod:`.options`).  ``SolverFactory`` plugins (``casadi_ipopt``, ``casadi_fatrop``, ``casadi_sqp``):
:mod:`.casadi_plugins`, imported by the registry before ``SolverFactory`` is asked for one of them.
Importing this package imports none of them.
"""

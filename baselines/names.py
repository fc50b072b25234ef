"""The names of the scripted controllers, their solvers and their presets, in one place.

Everything that lists them (the policies here, ``tunnelflight.eval``'s controller specs,
its tables and figures, the benches) imports these tuples; this module imports nothing,
so a spec can be checked without loading the MPC stack.
"""

CONTROLLERS = ("naive_mpc", "mpc_hc", "mpc_cbf")  # the paper's three, in its Table III order
SOLVERS = ("qp", "slsqp")  # DAQP/PIQP fast path, the paper's SciPy SLSQP
PRESETS = ("default", "paper")  # get_preset's names

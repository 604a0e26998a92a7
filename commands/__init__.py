"""The command line on top of everything (``dcukf ...``): argument parsing and dispatch (``cli``), and the
commands that print or write what a library function returns: ``run``, ``check``, ``estimators``, ``golden``,
``layout``, ``helics``; ``reproduce`` and ``study`` dispatch to the applications in ``dcukf.studies``."""

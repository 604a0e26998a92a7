"""Applications built on the framework (``dcukf.cosim``), above it: the paper's reproduction (``reproduce``)
and the sweep studies (``sweep``), sharing one module of Monte Carlo statistics (``stats``: per-estimator
figures with bootstrap intervals). Nothing in ``dcukf.cosim`` imports them; the CLI (``dcukf.commands``)
dispatches to them."""

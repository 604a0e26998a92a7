"""Hints for a missing extra fit how dcukf was installed: a checkout, a wheel or folder, an index."""

from __future__ import annotations

import sys

from dcukf.cosim.install_hint import extra_packages, install_hint, installed_from
from dcukf.plants.build import checkout_root


def test_the_hint_names_the_checkout_the_wheel_or_the_index_and_the_extras_packages():
    assert any(p.startswith("dask") for p in extra_packages("dask"))
    assert any(p.startswith("foxglove-sdk") for p in extra_packages("live"))
    if checkout_root() is not None:  # these tests run from a checkout (an editable install)
        assert installed_from() == ("checkout", str(checkout_root()))
        assert install_hint("dask").startswith(f"{sys.executable} -m pip install -e '{checkout_root()}[dask]'")
    wheel = install_hint("live", ("file", "/w/dcukf-0.2.0-py3-none-any.whl"))
    assert wheel.startswith(
        f"{sys.executable} -m pip install '/w/dcukf-0.2.0-py3-none-any.whl[live]' (or the "
        f"packages themselves: pip install 'foxglove-sdk>=0.30' 'websockets>=12'"
    )
    assert install_hint("helics", ("index", None)).startswith(f"{sys.executable} -m pip install 'dcukf[helics]'")
    assert extra_packages("no_such_extra") == [] and "(or the packages" not in install_hint("no_such_extra")

"""Messages name a built-in scenario by its name, never by the folder dcukf is installed in; a user's file
(also a copy of a built-in one) by its path."""

from __future__ import annotations

import warnings

import pytest

from dcukf.cosim.config.files import SCENARIO_DIR
from dcukf.cosim.errors import ScenarioError, ScenarioWarning, file_label
from dcukf.cosim.run.resolve import load_scenario


def test_a_builtin_scenario_is_named_by_name_in_errors_and_warnings(tmp_path):
    assert SCENARIO_DIR is not None
    builtin = SCENARIO_DIR / "wac_single_rate.toml"
    assert file_label(builtin) == "built-in scenario 'wac_single_rate'"
    err = ScenarioError("bad value", file=builtin, key="duration")
    assert str(err) == "built-in scenario 'wac_single_rate': duration: bad value" and str(SCENARIO_DIR) not in str(err)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ScenarioWarning)
        load_scenario("wac_single_rate").with_overrides(duration="0.5")  # an empty steady-state window
    texts = [str(w.message) for w in caught if issubclass(w.category, ScenarioWarning)]
    assert texts and all(t.startswith("built-in scenario 'wac_single_rate': duration: ") for t in texts)
    copy = tmp_path / "wac_single_rate.toml"
    copy.write_text(builtin.read_text())
    assert file_label(copy) == str(copy)  # the user's copy keeps its path
    with pytest.raises(ScenarioError, match=r"^" + str(copy).replace(".", r"\.") + ": scenario file not found"):
        copy.unlink()
        load_scenario(str(copy))

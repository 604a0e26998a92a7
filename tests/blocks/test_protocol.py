"""The node-group protocol (``blocks.estimators.protocol``) and the capability flags of the registry: every
built-in group implements the protocol and each capability its kind declares; a flag a group cannot honour
is refused at registration; the master reads the flags (not the group's methods)."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from blocks_test_networks import priors, three_inertia
from dcukf.blocks.errors import BlockError
from dcukf.blocks.estimators import (
    BlocksGroup,
    FilterNode,
    RunChunks,
    build_group,
    estimator_kind,
    estimator_kinds,
    register_estimator,
    unregister_estimator,
)
from dcukf.blocks.estimators.protocol import CAPABILITIES, NodeGroupProtocol
from dcukf.blocks.estimators.state_diffusion import StateDiffusionGroup

OPTIONS = {"hinf": {"theta": 30.0}}


def _build(kind: str, B: int = 2, **kw):
    model, sensors, nodes, _ = three_inertia()
    x0, P0 = priors(nodes, np.zeros(6), np.eye(6), B)
    return build_group(kind, nodes=nodes, model=model, sensors=sensors, x0=x0, P0=P0, options=OPTIONS.get(kind), **kw)


@pytest.mark.parametrize("kind", estimator_kinds())
def test_every_built_in_group_implements_the_protocol_and_its_declared_capabilities(kind):
    entry = estimator_kind(kind)
    assert entry.vectorized
    for group in (_build(kind), _build(kind, B=4, chunk=1)):  # chunk=1: split into parts over the runs
        assert isinstance(group, NodeGroupProtocol)
        for flag, proto in CAPABILITIES.items():
            assert getattr(entry, flag), (kind, flag)
            assert isinstance(group, proto), (kind, flag)
    chunked = _build(kind, B=4, chunk=1)
    assert isinstance(chunked, RunChunks) == (kind != "subspace")  # subspace is not chunkable


def test_a_kind_written_node_by_node_has_no_optional_capability():
    class ByNode(FilterNode):
        """A node-by-node kind."""

    register_estimator("by_node_test", fuses=False)(ByNode)
    try:
        entry = estimator_kind("by_node_test")
        assert not entry.vectorized
        assert not (entry.supports_weights or entry.supports_restart or entry.supports_delays)
        group = _build("by_node_test")
        assert isinstance(group, BlocksGroup) and isinstance(group, NodeGroupProtocol)
        for proto in CAPABILITIES.values():
            assert not isinstance(group, proto)
    finally:
        unregister_estimator("by_node_test")


@pytest.mark.parametrize("flag", sorted(CAPABILITIES))
def test_claiming_a_capability_without_a_group_of_ones_own_is_refused(flag):
    class ByNode(FilterNode):
        """A node-by-node kind."""

    with pytest.raises(BlockError, match=f"estimator 'claims_test': {flag} = True needs a node group of its own"):
        register_estimator("claims_test", **{flag: True})(ByNode)
    assert "claims_test" not in estimator_kinds()


class _Minimal:
    """A group class with the required protocol only (no optional capability): what a compiled kernel might
    start with."""

    rounds = 0


def test_a_group_class_lacking_a_capabilitys_methods_must_declare_it_false():
    class Minimal(FilterNode):
        """Minimal group."""

        group_class = _Minimal

    with pytest.raises(
        BlockError,
        match=r"estimator 'minimal_test': its group class _Minimal has no "
        r"set_current_weights \(TimeVaryingWeights\); register it with "
        r"supports_weights=False",
    ):
        register_estimator("minimal_test", fuses=False)(Minimal)
    register_estimator(
        "minimal_test", fuses=False, supports_weights=False, supports_restart=False, supports_delays=False
    )(Minimal)
    try:
        entry = estimator_kind("minimal_test")
        assert entry.vectorized and not (entry.supports_weights or entry.supports_restart or entry.supports_delays)
    finally:
        unregister_estimator("minimal_test")


def test_the_master_refuses_a_time_varying_graph_by_the_flag_not_by_the_groups_methods():
    """A kind whose group has set_current_weights (a StateDiffusionGroup) but that declares
    supports_weights=False is refused on a time-varying graph: the master reads the flag."""
    from dcukf.cosim.errors import CosimError
    from dcukf.cosim.run.assembly import assemble
    from dcukf.cosim.run.master import run_batch
    from dcukf.cosim.run.resolve import parse_scenario

    class NoWeights(FilterNode):
        """State diffusion that does not recompute its weights."""

        group_class = StateDiffusionGroup

    register_estimator("no_weights_test", supports_weights=False)(NoWeights)
    try:
        text = resources.files("dcukf.scenarios").joinpath("wac_single_rate.toml").read_text()
        text = text.replace(
            'links = { model = "ideal" }',
            'links = { model = "ideal" }\n\n[network.topology]\nmodel = "bernoulli"\np = 0.6\n',
        )
        text = (
            text[: text.index("[[estimators]]")]
            + '[[estimators]]\nname = "nw"\nkind = "no_weights_test"\n\n'
            + text[text.index("[metrics]") :]
        )
        sc = parse_scenario(text).with_overrides(runs=1, duration="2.5")
        setup = assemble(sc)
        try:
            with pytest.raises(CosimError, match="estimator 'nw' \\(no_weights_test\\) cannot recompute its weights"):
                run_batch(setup, [0], log_dir=None, log_level="none")
        finally:
            setup.close()
    finally:
        unregister_estimator("no_weights_test")

"""The campaign summary, built as the records arrive so that the main process keeps no record: every
registered summary metric with a one-pass form (``reductions.Fold``) is folded batch by batch; one without
is computed at the end over the records read back one at a time. Also collects the run facts ``dcukf run``
reports (plant failures, events)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from dcukf.cosim.campaign.reductions import SUMMARY_METRICS, EstimatorRecords
from dcukf.cosim.campaign.records import RunRecord
from dcukf.cosim.config.schema import Scenario


class SummaryAccumulator:
    """Per estimator of ``scenario``: the fold states of the summary metrics and the number of runs seen;
    ``plant_failed`` (run indices whose plant FMU failed) and ``events`` (run -> event texts, only runs that
    have some)."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self._states: dict[str, dict[str, Any]] = {e.name: {} for e in scenario.estimators}
        self._runs: dict[str, int] = {e.name: 0 for e in scenario.estimators}
        self.plant_failed: list[int] = []
        self.events: dict[int, list[str]] = {}

    def add(self, records: Sequence[RunRecord]) -> None:
        """Fold ``records`` (any chunk of finished runs, in any order) in."""
        records = list(records)
        for e in self.scenario.estimators:
            recs = [r for r in records if e.name in r.data]
            if not recs:
                continue
            view = EstimatorRecords(self.scenario, e.name, recs)
            states = self._states[e.name]
            for m in SUMMARY_METRICS:
                if m.fold is not None:
                    states[m.name] = m.fold.add(states.get(m.name), view)
            self._runs[e.name] += len(recs)
        for r in records:
            if r.plant_failed:
                self.plant_failed.append(r.run)
            if r.events:
                self.events[r.run] = list(r.events)

    def finish(self, records: Sequence[RunRecord]) -> dict[str, dict]:
        """Per estimator with at least one run: its kind and every registered summary metric, in
        registration order. ``records``: every finished run (read only for metrics without a fold)."""
        out: dict[str, dict] = {}
        for e in self.scenario.estimators:
            if not self._runs[e.name]:
                continue
            row: dict[str, Any] = {"kind": e.kind}
            states = self._states[e.name]
            for m in SUMMARY_METRICS:
                if m.fold is not None and m.name in states:
                    row[m.name] = m.fold.finish(states[m.name])
                else:
                    row[m.name] = m.compute(EstimatorRecords(self.scenario, e.name, _Having(records, e.name)))
            out[e.name] = row
        self.plant_failed.sort()
        return out


class _Having(Sequence[RunRecord]):
    """The records of ``records`` that hold estimator ``name``, read lazily (a record list of one campaign
    has every estimator in every record; a hand-made list may not)."""

    def __init__(self, records: Sequence[RunRecord], name: str):
        self._records = records
        self._name = name

    def __iter__(self):
        return (r for r in self._records if self._name in r.data)

    def __len__(self) -> int:
        return sum(1 for _ in self)

    def __getitem__(self, i):
        return list(self)[i]


def strict_json(value: Any) -> Any:
    """``value`` with every non-finite float (NaN, ±inf) replaced by None, numpy scalars and arrays made
    plain, so that ``json.dumps(..., allow_nan=False)`` writes strict JSON (NaN is not JSON)."""
    if isinstance(value, dict):
        return {str(k): strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):  # numpy scalar or array
        return strict_json(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value

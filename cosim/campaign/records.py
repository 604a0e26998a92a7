"""Per-run records of a campaign: ``RunRecord`` (one ``records/run<k>.npz`` file per finished run) and
``RecordList``, the finished runs of a campaign read back one at a time (so the main process does not hold
every record in memory)."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class RunRecord:
    """The reduced result of one run: ``data[estimator][metric]`` holds every registered run metric
    (``cosim.campaign.reductions.RUN_METRICS``: ``rmse``, ``diverged``, ``flagged``, ``scalars``,
    ``max_proj_eig``, ``nees``, and ``gramian_floor`` / the ``subspace`` estimators' ``ob_rank``, ``ob_rmse``,
    ``ob_peak``, ``ob_lam`` (``cosim.campaign.subspace_metrics``) where they apply); ``nodes``, ``wall`` (s) per
    estimator; ``plant_failed``, ``events``; ``key``: the campaign key of the settings that made it
    (``cosim.campaign.folder.campaign_key``: what ``resume`` compares)."""

    run: int
    seed: int
    scenario_hash: str
    data: dict[str, dict[str, np.ndarray]]
    nodes: dict[str, list[int]]
    plant_failed: bool = False
    events: list[str] = field(default_factory=list)
    wall: dict[str, float] = field(default_factory=dict)
    key: dict[str, str] = field(default_factory=dict)

    @property
    def gramian_floor(self) -> dict[str, np.ndarray]:
        """Per estimator that has it: the (L,) Gramian floor of the run."""
        return {name: d["gramian_floor"] for name, d in self.data.items() if "gramian_floor" in d}

    def save(self, path: Path) -> None:
        """Write the record to ``path`` (an .npz file, replaced atomically)."""
        arrays = {
            "run": self.run,
            "seed": self.seed,
            "scenario_hash": self.scenario_hash,
            "plant_failed": self.plant_failed,
            "events": np.array(self.events, dtype=str),
            "campaign_key": json.dumps(self.key, sort_keys=True),
        }
        for name, d in self.data.items():
            for k, v in d.items():
                arrays[f"{name}|{k}"] = v
            arrays[f"{name}|nodes"] = np.array(self.nodes[name])
            arrays[f"{name}|wall"] = self.wall.get(name, 0.0)
        tmp = path.with_suffix(".tmp.npz")
        try:
            np.savez(tmp, **arrays)
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise

    @classmethod
    def load(cls, path: Path) -> "RunRecord":
        """The record stored in ``path`` (a record written before campaign keys existed has ``key == {}``)."""
        with np.load(path) as z:
            key = json.loads(str(z["campaign_key"])) if "campaign_key" in z.files else {}
            rec = cls(
                run=int(z["run"]),
                seed=int(z["seed"]),
                scenario_hash=str(z["scenario_hash"]),
                data={},
                nodes={},
                plant_failed=bool(z["plant_failed"]),
                events=[str(e) for e in z["events"]],
                key=key,
            )
            for k in z.files:
                if "|" not in k:
                    continue
                name, what = k.split("|", 1)
                if what == "nodes":
                    rec.nodes[name] = [int(v) for v in z[k]]
                elif what == "wall":
                    rec.wall[name] = float(z[k])
                else:
                    rec.data.setdefault(name, {})[what] = z[k]
        return rec


def record_path(out: Path, run: int) -> Path:
    """The record file of run ``run`` in the campaign folder ``out``."""
    return Path(out) / "records" / f"run{run:04d}.npz"


class RecordList(Sequence[RunRecord]):
    """The records of a campaign's finished runs in run order. Backed by the record files of the
    campaign folder (each read when asked for, nothing kept), or by records held in memory (a campaign
    without an output folder)."""

    def __init__(
        self, runs: Sequence[int], *, folder: Path | None = None, memory: Mapping[int, RunRecord] | None = None
    ):
        if (folder is None) == (memory is None):
            raise ValueError("RecordList needs exactly one of folder and memory")
        self._runs = np.unique(np.asarray(runs, dtype=np.int64))  # sorted; an array('q') is not copied to ints
        self._folder = folder
        self._memory = memory

    @property
    def runs(self) -> list[int]:
        """The run indices, ascending."""
        return [int(k) for k in self._runs]

    def __len__(self) -> int:
        return int(self._runs.size)

    def _get(self, run: int) -> RunRecord:
        if self._memory is not None:
            return self._memory[run]
        return RunRecord.load(record_path(self._folder, run))

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self._get(int(k)) for k in self._runs[i]]
        return self._get(int(self._runs[i]))

    def __iter__(self) -> Iterator[RunRecord]:
        for k in self._runs:
            yield self._get(int(k))

    def __contains__(self, item: object) -> bool:
        return isinstance(item, RunRecord) and bool(np.isin(item.run, self._runs))

    def record(self, run: int) -> RunRecord:
        """The record of run ``run``; KeyError naming the finished runs otherwise."""
        i = int(np.searchsorted(self._runs, run))
        if i < self._runs.size and self._runs[i] == run:
            return self._get(int(run))
        raise KeyError(f"run {run} has no record; finished runs: {self.runs}")

"""MCAP run logs of dcukf: schemas, writer, reader, inspection, export, plots and trace comparison.

This package imports nothing else of dcukf. The file format is documented in ``docs/log-format.md``.

* ``RunLog(path, metadata=..., attachments=..., states=...)``: write one run in log format 2 (``logs.writer``);
  message builders in ``logs.messages``; the protobuf messages in ``logs.protospec``, their encoding and
  decoding in ``logs.protowire``.
* ``read(path, topics=None, recover=False) -> LogData``: numpy arrays per topic and field, formats 1 and 2
  (``logs.reader``).
* ``logs.inspect.summary``, ``logs.export.to_table`` / ``write_csv`` / ``write_npz``, ``logs.plot.plot_run``,
  ``logs.diff.diff``, ``logs.layout.foxglove_layout`` (Foxglove layouts; ``logs.paths`` evaluates their paths).
"""

from .diff import DiffReport, diff
from .errors import CorruptLogError, LogError
from .reader import ChannelInfo, LogData, Loss, read
from .writer import RunLog

__all__ = ["ChannelInfo", "CorruptLogError", "DiffReport", "LogData", "LogError", "Loss", "RunLog", "diff", "read"]

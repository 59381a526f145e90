"""Recording runs to MCAP and reading them back (beside the runtime; imports no other layer).

`Recorder` writes one self-contained MCAP file per run (topics in `plcnet.trace.recorder`),
`TraceReader` reads one back in log-time order, surviving a truncated end, and `canio` plugs the
format into python-can as the `.mcap` log format.
"""

from plcnet.trace.reader import TraceAttachment, TraceMessage, TraceReader, Truncation
from plcnet.trace.recorder import Recorder

__all__ = ["Recorder", "TraceAttachment", "TraceMessage", "TraceReader", "Truncation"]

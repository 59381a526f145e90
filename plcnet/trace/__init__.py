"""Recording runs to MCAP and reading them back (beside the runtime; imports no other layer).

`plcnet.trace.records` has one typed record per topic with its JSON schema; `Recorder` writes one
self-contained MCAP file per run, `TraceReader` yields the records back in log-time order and tells
a cut file (every complete chunk kept, `Truncation`) from a damaged one (`CorruptRecording`), and
`canio` plugs the format into python-can as the `.mcap` log format.
"""

from plcnet.trace.reader import CorruptRecording, TraceAttachment, TraceMessage, TraceReader, Truncation
from plcnet.trace.recorder import Recorder

__all__ = ["CorruptRecording", "Recorder", "TraceAttachment", "TraceMessage", "TraceReader", "Truncation"]

"""Suite-wide setup."""
from __future__ import annotations

import signal

# A shell starts a background job (`pytest &`, nohup, some CI runners) with SIGINT ignored, and an
# ignored signal stays ignored across exec: the children the tests Ctrl-C would never see it.
# Python's own handler here is reset to the default by exec, so every child starts as from a
# terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

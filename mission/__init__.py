"""Mission planning for multi-UAV data collection and TDoA positioning in a WSN.

Pure: no sockets, no clock reads, no printing. Progress goes through callbacks.
"""

import os

# OpenBLAS's idle threads spin for 2^28 clock cycles (about 0.1 s) after every call before they
# sleep. The planner makes tens of thousands of small calls (SLSQP's), so they never sleep and
# take a core from the thread doing the work: on a machine with other work running the
# arducopter preset planned in 29 s with 33 CPU-s, against 22 s and 21 CPU-s with 2^4 cycles,
# the same plan bit for bit (how many threads there are changes the arithmetic, how long they
# wait does not). OpenBLAS reads this when it loads, at numpy's import, so it is set before any
# module of ours imports numpy; a value the user set is kept.
os.environ.setdefault("OPENBLAS_THREAD_TIMEOUT", "4")

"""The real-time test bench: controller and plant as separate nodes over CAN.

The software counterpart of the paper's dSPACE experiment (section 6): the
offline controller code runs in real time against the compiled plant emulator
running in real time, and they talk through python-can with the DBC frames of
:mod:`maglev_control.canbus`. The delay in the loop comes from the real message
path and the operating system. Modules:

* :mod:`.config` — :class:`BenchConfig` (validated settings);
* :mod:`.link` — the python-can interfaces and the DBC codec;
* :mod:`.emulator` — :class:`PlantEmulator`, the plant advanced in real time;
* :mod:`.nodes` — the plant, controller and background-traffic nodes;
* :mod:`.supervisor` — :func:`run_bench`: start, watch, stop, save;
* :mod:`.result` — :class:`BenchResult`, timing, :func:`replay_offline`,
  :func:`compare_offline`.
"""

from .config import INTERFACES, BenchConfig
from .emulator import PlantEmulator
from .result import BenchResult, assemble, compare_offline, replay_offline
from .supervisor import BenchError, run_bench

__all__ = ["BenchConfig", "INTERFACES", "PlantEmulator", "BenchResult",
           "assemble", "compare_offline", "replay_offline", "BenchError", "run_bench"]

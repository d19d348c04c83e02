"""Settings of one bench run, validated at the boundary."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from ..errors import ConfigurationError, ParameterError, check_nonnegative, check_positive

__all__ = ["BenchConfig", "INTERFACES", "SCHEDULING", "REALTIME_PRIORITY"]

#: interfaces known to work here (the first two are tested) and the hardware ones
#: reached through the same setting (untested here: no hardware)
INTERFACES = ("virtual", "udp_multicast", "socketcan", "pcan", "kvaser", "vector", "ixxat",
              "slcan", "neovi", "gs_usb", "socketcand", "remote")

#: node scheduling settings (see ``BenchConfig.scheduling``)
SCHEDULING = ("auto", "realtime", "normal")
#: SCHED_FIFO priority of real-time node processes (1 lowest .. 99; the kernel's own
#: real-time threads run at 50 and above)
REALTIME_PRIORITY = 10


@dataclass(frozen=True)
class BenchConfig:
    """One bench run.

    Parameters
    ----------
    controller : str
        Registered controller name, or ``"package.module:Class"``.
    controller_params : dict
        Parameters of that controller (default: none, its defaults).
    duration_s : float
        Wall-clock length of the run [s] (0.2 .. 3600).
    rate_Hz : float
        Controller rate [Hz] (default 1 kHz; 10 .. 5000 on this kind of machine).
    sensor_rate_Hz : float or None
        Gap-sensor frame rate [Hz] (default: the controller rate).
    controller_phase : float
        Controller ticks lag the sensor samples by this fraction of a period
        (default 0.5: unsynchronised nodes; 0 puts the tick on the sample, a race).
    interface : str
        python-can interface: ``virtual`` (both nodes as threads of one process),
        ``udp_multicast`` (two processes; confined to the loopback interface unless
        ``loopback_only`` is False), or a hardware interface (``socketcan``, ``pcan``,
        ...: untested here; see the README).
    channel : str or None
        Interface channel (default: a fresh name/group for virtual and udp_multicast;
        required for hardware, e.g. ``can0``).
    bitrate : int
        Bit rate for hardware interfaces and the emulated arbitration [bit/s].
    port : int or None
        udp_multicast port (default: a free one, so concurrent benches never mix).
    loopback_only : bool
        udp_multicast: send and join on 127.0.0.1 only (default True).
    extra_delay_s, extra_delay_max_s : float
        Injected extra sensor-frame delay [s]: constant ``extra_delay_s``, or uniform
        in ``[extra_delay_s, extra_delay_max_s]`` (seeded) when the maximum is larger.
    bus_load : float
        Background load in [0, 1): real background frames on the interface, plus the
        arbitration delay a CAN bus at ``bitrate`` with that load gives the sensor frame
        (the discrete-event bus model), applied at the sensor before transmission.
    background_frames : bool
        Send the background frames for real (default True; with ``bus_load`` > 0).
    plant_input : {"current_lag", "current", "voltage"}
        Plant input model (default ``current_lag``: the chopper's current loop).
    current_lag_s : float
        Time constant of the ``current_lag`` input [s] (default 1 ms; > 0).
    mass_offset_kg : float
        Mass uncertainty of the emulated magnet [kg].
    gap_noise_m, velocity_noise_m_s, current_noise_A : float
        Sensor noise standard deviations of gap [m], velocity [m/s] and coil current [A]
        (seeded; default 0, >= 0).
    dt_s : float
        Emulator RK4 step [s] (default 10 us).
    watchdog_s : float
        The plant lands when no command arrived for this long [s] (default 50 ms).
    safe_band_m : (float, float)
        Once lifted, a gap outside this band lands the magnet [m].
    stop_commands_at_s : float or None
        Fault injection: the controller node goes silent at this time (tests the
        watchdog without killing a process).
    spin_s : float
        Busy-wait this long before each controller tick instead of sleeping (less
        jitter, more CPU; default 0.3 ms).
    scheduling : {"auto", "realtime", "normal"}
        Node processes' CPU scheduling from the start of the loop (after the kernels
        are loaded). ``realtime``: ``SCHED_FIFO`` at priority
        :data:`REALTIME_PRIORITY` (Linux; needs root or ``CAP_SYS_NICE``), so other
        work on the machine cannot hold a node off the CPU — refused with an error
        where the OS does not allow it. ``auto`` (default): real-time where allowed
        and ``spin_s`` is under half a period, else the normal scheduler. ``normal``:
        leave it. What each node got is in its status
        (``node_status[name]["scheduling"]``). Threads of the ``virtual``
        interface keep the calling process's scheduling.
    nodes : {"both", "controller", "plant"}
        Which nodes this bench runs. ``both`` (default): controller and plant
        emulator. ``controller``: the controller alone, against a plant elsewhere on
        the interface — a rig, or a plant emulator started with ``nodes="plant"``
        (the result then holds what the controller measured; there is no true
        state). ``plant``: the emulator alone, as a software rig for a controller
        elsewhere; its watchdog arms at the first command.
    controller_impl : {"numba", "c", "c-float32"}
        What the controller node runs: the compiled law (default), or the law exported to
        C (:mod:`maglev_control.export`, compiled by the system compiler) in float64 or
        float32 — the deployed code, in the real-time loop.
    live : bool
        Print a live status line (default False).
    seed : int
        Seeds the injected delays, the emulated bus, the background frames and the
        sensor noise (an integer >= 0).
    """

    controller: str = "pd"
    controller_params: dict[str, Any] = field(default_factory=dict)
    duration_s: float = 20.0
    rate_Hz: float = 1000.0
    sensor_rate_Hz: float | None = None
    controller_phase: float = 0.5
    interface: str = "virtual"
    channel: str | None = None
    bitrate: int = 500_000
    port: int | None = None
    loopback_only: bool = True
    extra_delay_s: float = 0.0
    extra_delay_max_s: float = 0.0
    bus_load: float = 0.0
    background_frames: bool = True
    plant_input: str = "current_lag"
    current_lag_s: float = 1e-3
    mass_offset_kg: float = 0.0
    gap_noise_m: float = 0.0
    velocity_noise_m_s: float = 0.0
    current_noise_A: float = 0.0
    dt_s: float = 1e-5
    watchdog_s: float = 0.05
    safe_band_m: tuple[float, float] = (0.002, 0.0155)
    stop_commands_at_s: float | None = None
    spin_s: float = 3e-4
    scheduling: str = "auto"
    nodes: str = "both"
    controller_impl: str = "numba"
    live: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        d = check_positive("duration_s", self.duration_s, "s")
        if not 0.2 <= d <= 3600.0:
            raise ParameterError(f"duration_s must lie in [0.2, 3600] s, got {d}")
        r = check_positive("rate_Hz", self.rate_Hz, "Hz")
        if not 10.0 <= r <= 5000.0:
            raise ParameterError(f"rate_Hz must lie in [10, 5000] Hz (a Python node on this "
                                 f"kind of machine sustains about 1-2 kHz), got {r}")
        if self.sensor_rate_Hz is not None:
            sr = check_positive("sensor_rate_Hz", self.sensor_rate_Hz, "Hz")
            if not 10.0 <= sr <= 5000.0:
                raise ParameterError(f"sensor_rate_Hz must lie in [10, 5000] Hz, got {sr}")
        if not 0.0 <= self.controller_phase < 1.0:
            raise ParameterError(f"controller_phase must lie in [0, 1), got "
                                 f"{self.controller_phase}")
        if self.nodes not in ("both", "controller", "plant"):
            raise ConfigurationError(f"nodes must be 'both', 'controller' or 'plant', got "
                                     f"{self.nodes!r}")
        if self.nodes != "both" and self.interface == "virtual":
            raise ConfigurationError(f"nodes={self.nodes!r} talks to a node in another "
                                     f"process: use a cross-process interface (udp_multicast "
                                     f"with a fixed port, or hardware), not 'virtual'")
        if self.nodes != "both" and self.interface == "udp_multicast" and not self.port:
            raise ConfigurationError(f"nodes={self.nodes!r} over udp_multicast needs the port "
                                     f"the other side uses (port=...)")
        if self.interface not in INTERFACES:
            raise ConfigurationError(f"interface must be one of {INTERFACES}, got "
                                     f"{self.interface!r}")
        if self.interface not in ("virtual", "udp_multicast") and not self.channel:
            raise ConfigurationError(f"interface {self.interface!r} needs a channel "
                                     f"(e.g. 'can0' for socketcan, 'PCAN_USBBUS1' for pcan)")
        check_positive("bitrate", self.bitrate, "bit/s")
        ed = check_nonnegative("extra_delay_s", self.extra_delay_s, "s")
        edm = check_nonnegative("extra_delay_max_s", self.extra_delay_max_s, "s")
        if max(ed, edm) > 0.25:
            raise ParameterError(f"extra delay must stay below 0.25 s, got {max(ed, edm)} s")
        if not 0.0 <= self.bus_load < 1.0:
            raise ParameterError(f"bus_load must lie in [0, 1), got {self.bus_load}")
        if self.bus_load > 0.0:  # the loop's own frames must fit under the load
            self.can_model().messages(self.sensor_period_s)
        check_positive("dt_s", self.dt_s, "s")
        w = check_positive("watchdog_s", self.watchdog_s, "s")
        if w < 2.0 / r:
            raise ParameterError(f"watchdog_s={w} s must be at least two controller periods "
                                 f"({2.0 / r} s)")
        lo, hi = self.safe_band_m
        if not 0.0 <= lo < hi:
            raise ParameterError(f"safe_band_m must be (low, high) with 0 <= low < high, got "
                                 f"{self.safe_band_m}")
        if self.stop_commands_at_s is not None:
            check_nonnegative("stop_commands_at_s", self.stop_commands_at_s, "s")
        check_nonnegative("spin_s", self.spin_s, "s")
        if self.controller_impl not in ("numba", "c", "c-float32"):
            raise ConfigurationError(f"controller_impl must be 'numba', 'c' or 'c-float32', "
                                     f"got {self.controller_impl!r}")
        if self.scheduling not in SCHEDULING:
            raise ConfigurationError(f"scheduling must be one of {SCHEDULING}, got "
                                     f"{self.scheduling!r}")
        if self.spin_s >= 0.5 / r and self.scheduling == "realtime":
            raise ParameterError(f"spin_s={self.spin_s} s must stay below half a controller "
                                 f"period ({0.5 / r} s) with scheduling='realtime': a "
                                 f"real-time node that spins that long would hold a core")
        for name in ("gap_noise_m", "velocity_noise_m_s", "current_noise_A"):
            check_nonnegative(name, getattr(self, name))
        check_positive("current_lag_s", self.current_lag_s, "s")  # the plant needs a lag > 0
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ParameterError(f"seed must be an integer >= 0, got {self.seed!r}")

    @property
    def period_s(self) -> float:
        """Controller period [s] (``1 / rate_Hz``)."""
        return 1.0 / self.rate_Hz

    @property
    def sensor_period_s(self) -> float:
        """Gap-sensor frame period [s] (``1 / sensor_rate_Hz``, else the controller's)."""
        return 1.0 / (self.sensor_rate_Hz or self.rate_Hz)

    @property
    def cross_process(self) -> bool:
        """Nodes run as separate processes (every interface but ``virtual``)."""
        return self.interface != "virtual"

    def plant_model(self):
        """The emulated plant of this run.

        Returns
        -------
        PlantModel
            One magnet with ``plant_input``, ``current_lag_s`` and ``mass_offset_kg``.
        """
        from ..plants import PlantModel

        return PlantModel(input=self.plant_input, current_lag_s=self.current_lag_s,
                          mass_offset_kg=self.mass_offset_kg)

    def can_model(self):
        """The CAN bus model behind ``bus_load``: the loop's sensor and command frames
        plus background traffic (no hop latency: the real software path adds its own).

        Returns
        -------
        CanBusDelay
            At ``bus_load`` and ``bitrate``, with the command frame, background traffic
            seeded by ``seed``.
        """
        from ..canbus.delaymodel import CanBusDelay

        return CanBusDelay(load=self.bus_load, bitrate=self.bitrate, command_frame=True,
                           hop_latency_s=0.0, traffic_seed=self.seed)

    def to_dict(self) -> dict[str, Any]:
        """The settings as a JSON-ready dictionary.

        Returns
        -------
        dict
            Field name to value, ``safe_band_m`` as a list (as written to
            ``raw/config.json``).
        """
        d = asdict(self)
        d["safe_band_m"] = list(self.safe_band_m)
        return d

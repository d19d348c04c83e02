"""The message path: python-can buses and the DBC frames the nodes exchange.

* :func:`open_bus` opens the configured python-can interface for one node.
  ``virtual`` connects threads of one process; ``udp_multicast`` connects
  processes — here confined to the loopback interface (``IP_MULTICAST_IF`` and
  the group membership on 127.0.0.1) and to a port of its own, so a bench never
  talks to the network or to another bench; hardware interfaces get the channel
  and bit rate and are otherwise python-can's business.
* :class:`Codec` encodes and decodes the two loop frames of the shipped DBC with
  cantools: ``GapSensor`` (gap in um, velocity in 0.01 mm/s, current in mA, an
  8-bit sample counter) and ``CurrentCommand`` (command in mA, the echoed sample
  counter, a 16-bit tick counter).
"""

from __future__ import annotations

import socket
import struct
import uuid
from typing import Any

from ..errors import ConfigurationError
from .config import BenchConfig

__all__ = ["open_bus", "Codec", "free_udp_port", "SENSOR_ID", "COMMAND_ID", "Unwrapper"]

SENSOR_ID = 0x100
COMMAND_ID = 0x110
MULTICAST_GROUP_V4 = "239.74.163.2"


def free_udp_port() -> int:
    """A UDP port nothing listens on now (bound on loopback, then released).

    Returns
    -------
    int
        The port number (free when checked; another program may take it later).
    """
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def resolve_channel(cfg: BenchConfig) -> dict[str, Any]:
    """Interface settings both nodes use (fresh channel and port when not given).

    Parameters
    ----------
    cfg : BenchConfig
        The run's settings (``interface``, ``channel``, ``port``, ``loopback_only``,
        ``bitrate``).

    Returns
    -------
    dict
        Keyword settings for :func:`open_bus`: ``interface`` and ``channel``, plus
        ``port`` and ``loopback_only`` (udp_multicast) or ``bitrate`` [bit/s] (hardware).
    """
    if cfg.interface == "virtual":
        return {"interface": "virtual", "channel": cfg.channel or f"maglev-{uuid.uuid4().hex}"}
    if cfg.interface == "udp_multicast":
        return {"interface": "udp_multicast", "channel": cfg.channel or MULTICAST_GROUP_V4,
                "port": cfg.port or free_udp_port(), "loopback_only": cfg.loopback_only}
    return {"interface": cfg.interface, "channel": cfg.channel, "bitrate": cfg.bitrate}


def _confine_to_loopback(bus, group: str) -> None:
    sock = bus._multicast._socket  # python-can keeps the socket here (4.x)
    if sock.family != socket.AF_INET:
        raise ConfigurationError("loopback confinement needs an IPv4 multicast group, got "
                                 f"{group!r}")
    g = socket.inet_aton(group)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_DROP_MEMBERSHIP,
                    g + struct.pack("@I", socket.INADDR_ANY))
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, g + socket.inet_aton("127.0.0.1"))
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)


def open_bus(link: dict[str, Any], receive_ids: tuple[int, ...] = ()):
    """A python-can bus for one node; ``receive_ids`` filters what it receives.

    Parameters
    ----------
    link : dict
        Interface settings, as :func:`resolve_channel` returns them.
    receive_ids : tuple of int
        11-bit identifiers the bus lets through; empty (default): no filter, every
        frame is received.

    Returns
    -------
    can.BusABC
        The open bus (the caller shuts it down). udp_multicast is confined to the
        loopback interface when ``link["loopback_only"]`` is true.

    Raises
    ------
    ConfigurationError
        When python-can cannot open the interface.
    """
    try:
        import can
    except ImportError as exc:  # pragma: no cover - a core dependency
        raise ImportError("the bench needs python-can: pip install python-can") from exc
    filters = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in receive_ids] or None
    kw = dict(link)
    loopback = kw.pop("loopback_only", False)
    try:
        if kw["interface"] == "udp_multicast":
            import can.interfaces.udp_multicast  # noqa: F401 - registers nothing, imports msgpack

            bus = can.Bus(interface="udp_multicast", channel=kw["channel"], port=kw["port"],
                          fd=False, can_filters=filters)
            if loopback:
                _confine_to_loopback(bus, kw["channel"])
            return bus
        return can.Bus(**kw, can_filters=filters)
    except (can.CanError, OSError, ImportError, ValueError) as exc:
        raise ConfigurationError(f"cannot open CAN interface {kw['interface']!r} on channel "
                                 f"{kw.get('channel')!r}: {exc}") from exc


class Unwrapper:
    """Turns a wrapping counter (mod ``modulus``) into a growing index.

    Frames can arrive out of order (random delays): a counter within half the
    modulus behind the newest maps to an older index, not a full wrap ahead.

    Parameters
    ----------
    modulus : int
        Counter range (256 for the 8-bit sample counter, 65536 for the 16-bit tick).

    Examples
    --------
    >>> u = Unwrapper(256)
    >>> [u(c) for c in (254, 255, 0, 1, 255, 2)]
    [254, 255, 256, 257, 255, 258]
    """

    def __init__(self, modulus: int) -> None:
        self.modulus = modulus
        self.half = modulus // 2
        self.last = -1

    def __call__(self, c: int) -> int:
        if self.last < 0:
            self.last = c
            return c
        full = self.last + ((c - self.last + self.half) % self.modulus) - self.half
        self.last = max(self.last, full)
        return full


class Codec:
    """DBC encoding of the loop frames (SI units in and out).

    Loads the shipped DBC (cantools) and checks that its loop frames still carry
    :data:`SENSOR_ID` and :data:`COMMAND_ID`.

    Raises
    ------
    ConfigurationError
        When the shipped DBC's loop frame identifiers changed.
    """

    #: resolutions of the DBC signals, SI: gap 1 um, velocity 10 um/s, current 1 mA
    GAP_STEP_M = 1e-6
    VELOCITY_STEP_M_S = 1e-5
    CURRENT_STEP_A = 1e-3

    def __init__(self) -> None:
        from ..canbus.traffic import COMMAND_NAME, SENSOR_NAME, load_dbc

        db = load_dbc()
        self._sensor = db.get_message_by_name(SENSOR_NAME)
        self._command = db.get_message_by_name(COMMAND_NAME)
        if (self._sensor.frame_id, self._command.frame_id) != (SENSOR_ID, COMMAND_ID):
            raise ConfigurationError("the shipped DBC's loop frame identifiers changed")

    @staticmethod
    def _clip(v: float, lo: float, hi: float) -> float:
        return lo if v < lo else hi if v > hi else v

    def encode_sensor(self, gap_m: float, velocity_m_s: float, current_A: float,
                      counter: int, status: int = 1) -> bytes:
        """The ``GapSensor`` frame of one sample.

        Values outside the signals' ranges are clipped to them.

        Parameters
        ----------
        gap_m : float
            Measured gap [m] (sent in 1 um steps, 0 .. 65.535 mm).
        velocity_m_s : float
            Measured velocity [m/s] (sent in 10 um/s steps, -0.32768 .. 0.32767 m/s).
        current_A : float
            Measured coil current [A] (sent in 1 mA steps, 0 .. 65.535 A).
        counter : int
            Sample counter (sent mod 256).
        status : int
            Sensor status byte (default 1; the plant node sends 0 once it is landing).

        Returns
        -------
        bytes
            The 8-byte payload.
        """
        return self._sensor.encode({
            "Gap": self._clip(gap_m * 1e3, 0.0, 65.535),
            "Velocity": self._clip(velocity_m_s * 1e3, -327.68, 327.67),
            "Current": self._clip(current_A, 0.0, 65.535),
            "Counter": counter % 256, "Status": status})

    def decode_sensor(self, data: bytes) -> tuple[float, float, float, int]:
        """Read a ``GapSensor`` frame.

        Parameters
        ----------
        data : bytes
            The frame's payload.

        Returns
        -------
        tuple of (float, float, float, int)
            ``(gap_m, velocity_m_s, current_A, counter)``: gap [m], velocity [m/s],
            coil current [A] and the sample counter (mod 256).
        """
        d = self._sensor.decode(data, decode_choices=False)
        return d["Gap"] * 1e-3, d["Velocity"] * 1e-3, d["Current"], int(d["Counter"])

    def encode_command(self, current_A: float, sample_counter: int, tick: int) -> bytes:
        """The ``CurrentCommand`` frame of one controller tick.

        Parameters
        ----------
        current_A : float
            Coil-current command [A] (sent in 1 mA steps, clipped to 0 .. 65.535 A).
        sample_counter : int
            Counter of the sample the command was computed from (echoed mod 256);
            negative: computed before any sample arrived (flagged, no echo).
        tick : int
            Controller tick counter (sent mod 65536).

        Returns
        -------
        bytes
            The 8-byte payload.
        """
        return self._command.encode({"CurrentCmd": self._clip(current_A, 0.0, 65.535),
                                     "Counter": max(sample_counter, 0) % 256,
                                     "Tick": tick % 65536,
                                     "Reserved": 1 if sample_counter < 0 else 0})

    def decode_command(self, data: bytes) -> tuple[float, int, int]:
        """Read a ``CurrentCommand`` frame.

        Parameters
        ----------
        data : bytes
            The frame's payload.

        Returns
        -------
        tuple of (float, int, int)
            ``(current_A, sample_counter, tick)``: the command [A], the echoed sample
            counter (mod 256; -1 when the command was flagged as computed before any
            sample) and the tick counter (mod 65536).
        """
        d = self._command.decode(data, decode_choices=False)
        echo = -1 if int(d["Reserved"]) & 1 else int(d["Counter"])
        return d["CurrentCmd"], echo, int(d["Tick"])

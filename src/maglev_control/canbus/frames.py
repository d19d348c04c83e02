"""CAN frames: bit counts, CRC-15, exact bit stuffing, bit rates.

Classical CAN 2.0A (11-bit) and 2.0B (29-bit) data frames follow ISO 11898-1.
Counting as Davis, Burns, Bril & Lukkien (2007), *Controller Area Network (CAN)
schedulability analysis: refuted, revisited and revised*, a frame with ``n`` data
bytes occupies the bus for

* ``g + 8n + 13`` bits without stuffing, with ``g = 34`` (11-bit id) or ``54``
  (29-bit id): 111 bits for 8 bytes and an 11-bit id; the 13 are the CRC
  delimiter, the ACK slot and delimiter, 7 bits of end of frame and the 3-bit
  interframe space;
* at most ``g + 8n + 13 + floor((g + 8n - 1) / 4)`` bits with stuffing (135).

Stuffing applies from the start-of-frame bit through the CRC sequence: after five
equal bits the transmitter inserts one of the opposite value (which counts in the
next run). :func:`stuffed_frame_bits` computes a given frame's exact length from
its actual bits, so random payloads give the real length distribution.

CAN FD (:func:`fd_frame_time`) is given as the worst-case bound of the frame
format (arbitration at the nominal rate, data phase at the data rate, fixed stuff
bits in the CRC field); its exact bit pattern is not simulated.
"""

from __future__ import annotations

import math
import re

import numpy as np
from numba import njit

from ..errors import ParameterError

__all__ = [
    "BITRATES",
    "parse_bitrate",
    "unstuffed_bits",
    "worst_case_bits",
    "crc15",
    "frame_bits",
    "stuffed_frame_bits",
    "count_stuff_bits",
    "fd_frame_time",
    "FD_PAYLOADS",
    "stuffed_body_bits",
]

#: Classical CAN bit rates accepted by name [bit/s].
BITRATES = {"125k": 125_000, "250k": 250_000, "500k": 500_000, "1M": 1_000_000}
#: CAN FD data-phase rates commonly used [bit/s].
FD_DATA_RATES = {"1M": 1_000_000, "2M": 2_000_000, "4M": 4_000_000, "5M": 5_000_000,
                 "8M": 8_000_000}
#: Payload sizes a CAN FD frame can carry [bytes].
FD_PAYLOADS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)

_TAIL_BITS = 13  # CRC delimiter, ACK slot, ACK delimiter, EOF (7), IFS (3)
_IFS_BITS = 3


def parse_bitrate(spec: str | int | float, allowed: dict[str, int] = BITRATES) -> int:
    """A bit rate from ``"500k"``, ``"1M"``, ``500000`` ... [bit/s]; must be a standard one.

    Parameters
    ----------
    spec : str, int or float
        A number [bit/s], or a string such as ``"500k"``, ``"1M"``, ``"250kbit/s"``
        (suffix ``k``/``K`` = 1e3, ``m``/``M`` = 1e6; ``bit/s`` or ``bps`` optional).
    allowed : dict of str to int
        The accepted rates, name to bit rate [bit/s] (default :data:`BITRATES`).

    Returns
    -------
    int
        The bit rate [bit/s].

    Raises
    ------
    ParameterError
        For a string that is not a bit rate, or a rate not in ``allowed``.

    Examples
    --------
    >>> parse_bitrate("500k"), parse_bitrate("1M"), parse_bitrate(250_000)
    (500000, 1000000, 250000)
    """
    if isinstance(spec, str):
        m = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([kKmM]?)(?:bit/s|bps)?\s*", spec)
        if not m:
            raise ParameterError(f"cannot read bit rate {spec!r}; use one of {list(allowed)}")
        value = float(m.group(1)) * {"": 1, "k": 1e3, "K": 1e3, "m": 1e6, "M": 1e6}[m.group(2)]
    else:
        value = float(spec)
    if int(value) not in allowed.values():
        raise ParameterError(f"unknown bit rate {spec!r}; allowed: "
                             f"{', '.join(f'{k} ({v} bit/s)' for k, v in allowed.items())}")
    return int(value)


def _check_payload(n_bytes: int) -> int:
    if not isinstance(n_bytes, (int, np.integer)) or not 0 <= n_bytes <= 8:
        raise ParameterError(f"a classical CAN frame carries 0..8 data bytes, got {n_bytes!r}")
    return int(n_bytes)


def _check_id(can_id: int, extended: bool) -> int:
    if extended and not 0 <= can_id < 1 << 29:
        raise ParameterError(f"a 29-bit identifier must lie in [0, 2^29), got {can_id}")
    if not extended and not 0 <= can_id < 1 << 11:
        raise ParameterError(f"an 11-bit identifier must lie in [0, 2048), got {can_id}")
    return int(can_id)


def _g(extended: bool) -> int:
    return 54 if extended else 34


def unstuffed_bits(n_bytes: int, extended: bool = False) -> int:
    """Bits on the bus without stuffing, interframe space included: ``g + 8n + 13``.

    Parameters
    ----------
    n_bytes : int
        Data bytes, 0..8.
    extended : bool
        29-bit identifier (``g = 54``; default False: 11-bit, ``g = 34``).

    Returns
    -------
    int
        Frame length [bit].

    Raises
    ------
    ParameterError
        For ``n_bytes`` outside 0..8.
    """
    return _g(extended) + 8 * _check_payload(n_bytes) + _TAIL_BITS


def worst_case_bits(n_bytes: int, extended: bool = False) -> int:
    """Worst-case bits with stuffing (Davis et al. 2007): ``g + 8n + 13 + floor((g+8n-1)/4)``.

    Parameters
    ----------
    n_bytes : int
        Data bytes, 0..8.
    extended : bool
        29-bit identifier (``g = 54``; default False: 11-bit, ``g = 34``).

    Returns
    -------
    int
        Longest possible frame length [bit], interframe space included.

    Raises
    ------
    ParameterError
        For ``n_bytes`` outside 0..8.

    Examples
    --------
    An 8-byte frame with an 11-bit identifier, without and with worst-case stuffing:

    >>> unstuffed_bits(8), worst_case_bits(8)
    (111, 135)
    """
    n = _check_payload(n_bytes)
    g = _g(extended)
    return g + 8 * n + _TAIL_BITS + (g + 8 * n - 1) // 4


def crc15(bits: list[int]) -> int:
    """CAN's CRC-15 (polynomial 0x4599) over a bit sequence, MSB first.

    Parameters
    ----------
    bits : list of int
        The bits (0 or 1), first transmitted first.

    Returns
    -------
    int
        The 15-bit CRC (0 .. 0x7FFF).
    """
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def _bits(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - k)) & 1 for k in range(width)]


def frame_bits(can_id: int, data: bytes, extended: bool = False) -> list[int]:
    """The unstuffed bits from SOF through the CRC sequence of a data frame.

    Parameters
    ----------
    can_id : int
        Identifier: 11-bit, or 29-bit when ``extended``.
    data : bytes
        The payload, 0..8 bytes.
    extended : bool
        29-bit identifier (CAN 2.0B; default False: 11-bit, CAN 2.0A).

    Returns
    -------
    list of int
        The bits (0 or 1) in transmission order: SOF, arbitration and control fields,
        data, CRC-15.

    Raises
    ------
    ParameterError
        For more than 8 data bytes or an identifier out of range.
    """
    data = bytes(data)
    n = _check_payload(len(data))
    _check_id(can_id, extended)
    if extended:
        head = ([0] + _bits(can_id >> 18, 11) + [1, 1] + _bits(can_id & 0x3FFFF, 18)
                + [0, 0, 0])  # SOF, base id, SRR, IDE, ext id, RTR, r1, r0
    else:
        head = [0] + _bits(can_id, 11) + [0, 0, 0]  # SOF, id, RTR, IDE, r0
    bits = head + _bits(n, 4)
    for byte in data:
        bits += _bits(byte, 8)
    return bits + _bits(crc15(bits), 15)


def count_stuff_bits(bits: list[int]) -> int:
    """Stuff bits a transmitter inserts into ``bits`` (runs of five, stuff bits count).

    Parameters
    ----------
    bits : list of int
        The unstuffed bits (0 or 1), e.g. from :func:`frame_bits`.

    Returns
    -------
    int
        Number of stuff bits.
    """
    stuffed = 0
    run_val, run_len = -1, 0
    for b in bits:
        if b == run_val:
            run_len += 1
        else:
            run_val, run_len = b, 1
        if run_len == 5:
            stuffed += 1
            run_val, run_len = 1 - b, 1  # the stuff bit starts a new run
    return stuffed


def stuffed_frame_bits(can_id: int, data: bytes, extended: bool = False) -> int:
    """Exact bus bits of this frame, stuffing and interframe space included.

    Parameters
    ----------
    can_id : int
        Identifier: 11-bit, or 29-bit when ``extended``.
    data : bytes
        The payload, 0..8 bytes.
    extended : bool
        29-bit identifier (CAN 2.0B; default False: 11-bit, CAN 2.0A).

    Returns
    -------
    int
        Frame length [bit], SOF through the interframe space.

    Raises
    ------
    ParameterError
        For more than 8 data bytes or an identifier out of range.
    """
    bits = frame_bits(can_id, data, extended)
    return len(bits) + count_stuff_bits(bits) + _TAIL_BITS


def fd_frame_time(n_bytes: int, nominal_bps: int, data_bps: int, extended: bool = False,
                  brs: bool = True) -> float:
    """Worst-case duration [s] of a CAN FD data frame (bit-rate switch when ``brs``).

    Arbitration phase (nominal rate): SOF, identifier, RRS, IDE, FDF, res, BRS
    (17 bits, 37 with a 29-bit id) with worst-case dynamic stuffing; data phase: ESI,
    DLC, data, stuff count (4), CRC-17 (payloads <= 16 bytes) or CRC-21 with its
    fixed stuff bits, and the CRC delimiter; then ACK, EOF and IFS at the nominal rate.

    Parameters
    ----------
    n_bytes : int
        Data bytes, one of :data:`FD_PAYLOADS` (0..8, 12, 16, 20, 24, 32, 48, 64).
    nominal_bps : int
        Nominal (arbitration-phase) bit rate [bit/s].
    data_bps : int
        Data-phase bit rate [bit/s] (used when ``brs``).
    extended : bool
        29-bit identifier (default False).
    brs : bool
        Bit-rate switch: the data phase at ``data_bps`` (default True); False: the
        whole frame at ``nominal_bps``.

    Returns
    -------
    float
        Worst-case frame duration [s], interframe space included.

    Raises
    ------
    ParameterError
        For an ``n_bytes`` that is not a CAN FD payload size.
    """
    if n_bytes not in FD_PAYLOADS:
        raise ParameterError(f"a CAN FD frame carries one of {FD_PAYLOADS} bytes, "
                             f"got {n_bytes!r}")
    arb = 37 if extended else 17
    data_bits = 1 + 4 + 8 * n_bytes
    crc = 17 if n_bytes <= 16 else 21
    fixed_stuff = math.ceil(crc / 4) + 1  # one before the stuff count, one every 4 CRC bits
    dyn_stuff = (arb + data_bits - 1) // 4
    # attribute dynamic stuff bits to the phases in proportion (worst case)
    arb_stuff = dyn_stuff * arb / (arb + data_bits)
    data_stuff = dyn_stuff - arb_stuff
    phase_data = data_bits + data_stuff + 4 + crc + fixed_stuff + 1
    phase_nom = arb + arb_stuff + 2 + 7 + _IFS_BITS
    rate = data_bps if brs else nominal_bps
    return phase_nom / nominal_bps + phase_data / rate


@njit(cache=True, inline="always")
def _put(bits, k, value, width):
    """Write ``value`` MSB first as ``width`` bits at ``bits[k:]``; return the next index."""
    for j in range(width):
        bits[k + j] = (value >> (width - 1 - j)) & 1
    return k + width


@njit(cache=True)
def _stuffed_body_bits_jit(can_id, extended, data):
    """SOF..CRC bits plus stuff bits of a data frame (compiled twin of the Python path)."""
    n = data.shape[0]
    bits = np.empty(54 + 8 * 8 + 15, dtype=np.int64)
    k = _put(bits, 0, 0, 1)  # SOF
    if extended:
        k = _put(bits, k, can_id >> 18, 11)  # base identifier
        k = _put(bits, k, 3, 2)  # SRR, IDE
        k = _put(bits, k, can_id & 0x3FFFF, 18)  # identifier extension
    else:
        k = _put(bits, k, can_id, 11)
    k = _put(bits, k, 0, 3)  # RTR, (r1,) r0 / RTR, IDE, r0
    k = _put(bits, k, n, 4)  # DLC
    for b in range(n):
        k = _put(bits, k, data[b], 8)
    crc = 0
    for j in range(k):
        nxt = bits[j] ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    k = _put(bits, k, crc, 15)
    stuffed = 0
    run_val = -1
    run_len = 0
    for j in range(k):
        b = bits[j]
        if b == run_val:
            run_len += 1
        else:
            run_val = b
            run_len = 1
        if run_len == 5:
            stuffed += 1
            run_val = 1 - b
            run_len = 1
    return k + stuffed


def stuffed_body_bits(can_id: int, data: bytes | np.ndarray, extended: bool = False) -> int:
    """Fast exact SOF..CRC length with stuffing (compiled); equals
    ``len(frame_bits) + count_stuff_bits(frame_bits)``.

    The identifier and the payload size are checked as :func:`frame_bits` checks them
    (the compiled twin writes into a fixed classic-CAN buffer).

    Parameters
    ----------
    can_id : int
        Identifier: 11-bit, or 29-bit when ``extended``.
    data : bytes or numpy.ndarray
        The payload, 0..8 bytes (an array is taken as ``uint8``).
    extended : bool
        29-bit identifier (default False).

    Returns
    -------
    int
        Bits from SOF through the CRC sequence, stuff bits included (no CRC
        delimiter, ACK, EOF or interframe space).
    """
    arr = np.frombuffer(bytes(data), dtype=np.uint8) if not isinstance(data, np.ndarray) \
        else data.astype(np.uint8)
    if arr.ndim != 1 or arr.size > 8:
        raise ParameterError(f"a classic CAN payload has 0..8 bytes, got {arr.size}")
    return int(_stuffed_body_bits_jit(_check_id(int(can_id), extended), bool(extended), arr))

"""A CAN-bus model: frames, a discrete-event bus, response-time analysis, traffic.

The question it answers: *at this bit rate, with this traffic, what delay does my
gap sensor see, and does levitation survive it?* :class:`CanBusDelay` plugs the
bus into the engine as a measurement delay model.
"""

from .bus import BusResult, CanBus, Message, MessageLog
from .delaymodel import DEFAULT_DRIFT_PPM, DEFAULT_JITTER_FRACTION, CanBusDelay
from .frames import (
    BITRATES,
    crc15,
    fd_frame_time,
    parse_bitrate,
    stuffed_body_bits,
    stuffed_frame_bits,
    unstuffed_bits,
    worst_case_bits,
)
from .rta import ResponseTime, response_times
from .traffic import background_messages, load_dbc, loop_messages, message_frame_bits

__all__ = [
    "BusResult", "CanBus", "Message", "MessageLog", "CanBusDelay", "DEFAULT_DRIFT_PPM",
    "DEFAULT_JITTER_FRACTION", "BITRATES", "crc15",
    "fd_frame_time", "parse_bitrate", "stuffed_body_bits", "stuffed_frame_bits",
    "unstuffed_bits", "worst_case_bits", "ResponseTime", "response_times",
    "background_messages", "load_dbc", "loop_messages", "message_frame_bits",
]

# cmmwire: the microcmm wire protocol between the controller and the host (see SPEC.md).
# Sans-IO and written in the subset of Python that runs unchanged on CPython and
# MicroPython: no dataclasses, enum, typing or annotations, integers on the hot paths.

from .codec import BY_ID, BY_NAME, Message
from .framing import MAX_PAYLOAD, MAX_STUFFED, Decoder, encode
from .link import ControllerLink, HostLink
from .table import ERRORS, FAULTS, MESSAGES, PROTOCOL_VERSION, TABLE_HASH

__all__ = ["BY_ID", "BY_NAME", "Message", "MAX_PAYLOAD", "MAX_STUFFED", "Decoder", "encode",
           "ControllerLink", "HostLink", "ERRORS", "FAULTS", "MESSAGES", "PROTOCOL_VERSION", "TABLE_HASH"]

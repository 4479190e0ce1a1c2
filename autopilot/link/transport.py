"""A MAVLink 2 endpoint on an asyncio datagram transport (UDP), built on pymavlink's parser.

One :class:`MavlinkEndpoint` owns one UDP socket and one ``pymavlink.dialects.v20.ardupilotmega``
``MAVLink`` object (its own parser state, sequence number, signing state and our own
``srcSystem``/``srcComponent``): nothing here touches mavutil or the process-wide ``MAVLINK20``
switch. A datagram that is a run of whole MAVLink 2 packets is framed from the headers and each
packet decoded by pymavlink's ``decode``; anything else goes through ``parse_buffer`` with
``robust_parsing = True``, one datagram at a time, the parser reset at every datagram boundary, so
a truncated datagram never swallows the next one.

What is received is filtered, in order, and every drop is counted (:class:`LinkCounters`):

1. oversized datagrams (``> max_datagram`` bytes) and datagrams that do not start with a MAVLink
   marker (0xFD / 0xFE) are dropped before parsing (cheap under a garbage flood);
2. what pymavlink reports as bad data (bad CRC, bad length, bad prefix), truncated trailers and
   unknown message ids are counted and dropped;
3. with a signing key set, unsigned and badly signed packets are refused (MAVLink 2 signing,
   ``MAVLinkSigning`` fields set as ``mavutil.mavfile.setup_signing`` does);
4. packets whose source system is not the vehicle's sysid are counted, logged at a rate-limited
   warning, and dropped (a datagram that is one such packet is dropped on its header alone,
   before the CRC and the parse, so a flood from another system is cheap).

Accepted messages go to the callback when one is given (called on the event loop thread; a
second one, ``on_datagram``, once a datagram's messages have all been handled), else to a bounded
queue (:meth:`MavlinkEndpoint.recv` or :meth:`MavlinkEndpoint.drain`; when full, the oldest
message is dropped and counted). One consumer or the other: a queue beside a callback would fill
with what nobody reads and count every later message as dropped. Every accepted inbound packet
and every outbound packet can be recorded in a .tlog (``recorder``); refused packets are only
counted.

Without signing, the source sysid is only a claim: anyone who can reach the port can pretend to
be the vehicle (and, for udpin, become the address we answer). Configure signing where that
matters.

Endpoint URLs: ``udpin:HOST:PORT`` binds HOST:PORT and answers the address the vehicle spoke
from (mavutil's ``udpin``), locked to the first one heard: on an unsigned link a packet that
claims the vehicle's sysid from another address is dropped and counted (``foreign_source``),
so forged heartbeats cannot divert the setpoints; ``udpout:HOST:PORT`` sends to HOST:PORT from
an ephemeral local port and receives the replies there (mavutil's ``udpout``).

Thread rule: everything runs on the event loop thread; from another thread use
:meth:`MavlinkEndpoint.send_threadsafe`.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import math
import socket
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from typing import Any, Protocol, TypeAlias

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.ardusub.identity import COMPANION_COMPONENT, GCS_SYSID_DEFAULT, VEHICLE_SYSID_DEFAULT
from autopilot.ardusub.signing import (
    SafeSigningMAVLink,
    setup_signing,
    signing_key_from_passphrase,
    signing_timestamp_now,
)
from autopilot.config import Section

log = logging.getLogger(__name__)

MAVLinkMessage: TypeAlias = mavlink2.MAVLink_message  # pymavlink is untyped: Any to the checker
MessageCallback = Callable[[MAVLinkMessage], None]

_MARKERS = (mavlink2.PROTOCOL_MARKER_V2, mavlink2.PROTOCOL_MARKER_V1)
_V2_MIN_PACKET = mavlink2.HEADER_LEN_V2 + 2   # header and CRC: a MAVLink 2 packet of no payload


def _v2_packet_size(data: bytes, i: int) -> int:
    """The length (bytes) of the MAVLink 2 packet whose header starts at ``data[i]`` (payload
    length, header, CRC, and the signature when its incompat flag says signed)."""
    signed = data[i + 2] & mavlink2.MAVLINK_IFLAG_SIGNED
    return _V2_MIN_PACKET + data[i + 1] + (mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0)
_WARN_INTERVAL_S = 5.0


class Recorder(Protocol):
    """Anything that records raw MAVLink bytes (e.g. :class:`autopilot.link.tlog.TlogWriter`)."""

    def write(self, raw: bytes) -> None: ...


PacketTap = Callable[[bytes, bool], None]
"""``tap(raw, inbound)``: one accepted inbound (True) or sent (False) packet; must not block."""


class LinkError(ValueError):
    """An endpoint URL or setting is invalid."""


@dataclass(frozen=True)
class EndpointAddress:
    """A parsed endpoint URL: ``mode`` is ``udpin`` (bind) or ``udpout`` (send to)."""

    mode: str
    host: str
    port: int

    @staticmethod
    def parse(url: str) -> EndpointAddress:
        """Parse ``udpin:HOST:PORT`` or ``udpout:HOST:PORT``; raise LinkError naming the problem."""
        parts = url.split(":")
        if len(parts) != 3 or parts[0] not in ("udpin", "udpout"):
            raise LinkError(f"endpoint {url!r}: expected udpin:HOST:PORT or udpout:HOST:PORT")
        mode, host, port_text = parts
        try:
            port = int(port_text)
        except ValueError:
            raise LinkError(f"endpoint {url!r}: port {port_text!r} is not an integer") from None
        if not 0 <= port <= 65535 or (mode == "udpout" and port == 0):
            raise LinkError(f"endpoint {url!r}: port {port} out of range")
        if not host:
            raise LinkError(f"endpoint {url!r}: empty host")
        return EndpointAddress(mode, host, port)


@dataclass(frozen=True)
class LinkSettings:
    """How one endpoint talks to one vehicle.

    ``source_system``/``source_component``: our own ids on the wire (ArduSub only obeys
    MANUAL_CONTROL / RC_CHANNELS_OVERRIDE from its GCS sysid, ``SYSID_MYGCS``, default 255; 191 is
    MAV_COMP_ID_ONBOARD_COMPUTER). ``vehicle_sysid``: accept only this source system (``None``:
    any). ``signing_key``: 32 bytes; when set, outgoing packets are signed (``sign_outgoing``) and
    unsigned or badly signed incoming packets are refused, except message types named in
    ``allow_unsigned``. ``queue_size``: bound of the receive queue. ``max_datagram``: larger
    datagrams are dropped unparsed. ``receive_buffer``: the socket's SO_RCVBUF (bytes) asked of the
    kernel, so that bursts wait in the kernel rather than being lost (under a sustained flood the
    kernel still drops datagrams, good ones included, once the buffer is full).
    """

    url: str
    source_system: int = GCS_SYSID_DEFAULT
    source_component: int = COMPANION_COMPONENT
    vehicle_sysid: int | None = VEHICLE_SYSID_DEFAULT
    signing_key: bytes | None = None
    sign_outgoing: bool = True
    link_id: int = 0
    allow_unsigned: frozenset[str] = frozenset()
    queue_size: int = 512
    max_datagram: int = 4096
    receive_buffer: int = 1 << 20

    def __post_init__(self) -> None:
        EndpointAddress.parse(self.url)
        for name in ("source_system", "source_component", "link_id"):
            value = getattr(self, name)
            if not 0 <= value <= 255:
                raise LinkError(f"{name} = {value}: expected 0..255")
        if self.vehicle_sysid is not None and not 1 <= self.vehicle_sysid <= 255:
            raise LinkError(f"vehicle_sysid = {self.vehicle_sysid}: expected 1..255 or None")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise LinkError(f"signing_key: expected 32 bytes, got {len(self.signing_key)}")
        if self.queue_size < 1 or self.max_datagram < 12:
            raise LinkError("queue_size must be >= 1 and max_datagram >= 12")
        unknown = sorted(n for n in self.allow_unsigned if not hasattr(mavlink2, f"MAVLINK_MSG_ID_{n}"))
        if unknown:
            raise LinkError(f"allow_unsigned: unknown MAVLink message type(s) {', '.join(unknown)}")

    @staticmethod
    def from_section(section: Section) -> LinkSettings:
        """Read a config section; every problem is a ConfigError naming file and key.

        Keys: ``url`` (required), ``source_system`` (255), ``source_component`` (191),
        ``vehicle_sysid`` (1; null for any), ``signing`` (optional mapping: ``passphrase`` or
        ``key_hex`` (64 hex digits), ``sign_outgoing`` (true), ``link_id`` (0),
        ``allow_unsigned`` (list of message names, [])), ``queue_size`` (512),
        ``max_datagram`` (4096). Unknown keys are errors.
        """
        url = section.take_str("url")
        try:
            EndpointAddress.parse(url)
        except LinkError as exc:
            raise section.error("url", str(exc)) from None
        source_system = section.take_int("source_system", GCS_SYSID_DEFAULT, min=1, max=255)
        source_component = section.take_int("source_component", COMPANION_COMPONENT, min=0, max=255)
        vehicle_sysid = section.take_raw("vehicle_sysid", VEHICLE_SYSID_DEFAULT)
        valid_sysid = (isinstance(vehicle_sysid, int) and not isinstance(vehicle_sysid, bool)
                       and 1 <= vehicle_sysid <= 255)
        if vehicle_sysid is not None and not valid_sysid:
            raise section.error("vehicle_sysid", f"expected an integer 1..255 or null, got {vehicle_sysid!r}")
        key: bytes | None = None
        sign_outgoing, link_id, allow_unsigned = True, 0, frozenset[str]()
        if section.has("signing"):
            signing = section.take_section("signing")
            passphrase = signing.take_str("passphrase", "")
            key_hex = signing.take_str("key_hex", "")
            if bool(passphrase) == bool(key_hex):
                raise signing.error("passphrase", "give exactly one of passphrase and key_hex")
            if passphrase:
                key = signing_key_from_passphrase(passphrase)
            else:
                try:
                    key = bytes.fromhex(key_hex)
                except ValueError:
                    key = b""
                if len(key) != 32:
                    raise signing.error("key_hex", "expected 64 hexadecimal digits (32 bytes)")
            sign_outgoing = signing.take_bool("sign_outgoing", True)
            link_id = signing.take_int("link_id", 0, min=0, max=255)
            names = signing.take_list("allow_unsigned", [])
            bad = [n for n in names if not isinstance(n, str) or not hasattr(mavlink2, f"MAVLINK_MSG_ID_{n}")]
            if bad:
                raise signing.error("allow_unsigned", f"unknown MAVLink message name(s) {bad!r}")
            allow_unsigned = frozenset(names)
            signing.done()
        queue_size = section.take_int("queue_size", 512, min=1, max=1_000_000)
        max_datagram = section.take_int("max_datagram", 4096, min=12, max=65535)
        section.done()
        return LinkSettings(url, source_system, source_component, vehicle_sysid, key, sign_outgoing,
                            link_id, allow_unsigned, queue_size, max_datagram)


@dataclass
class LinkCounters:
    """What an endpoint saw and did, since it opened. All counts are cumulative.

    ``bad_packets`` counts every datagram or packet that was dropped as malformed (it includes
    ``bad_crc``, ``truncated``, ``oversized``, ``bad_prefix`` and ``unknown_type``); signing
    refusals (``unsigned``, ``bad_signature``) and ``wrong_sysid`` are counted apart.
    """

    datagrams_in: int = 0
    bytes_in: int = 0
    packets_in: int = 0  # accepted messages
    bad_packets: int = 0
    bad_crc: int = 0
    bad_prefix: int = 0
    truncated: int = 0
    oversized: int = 0
    unknown_type: int = 0
    unsigned: int = 0
    bad_signature: int = 0
    wrong_sysid: int = 0
    foreign_source: int = 0  # udpin: a packet from another address than the locked vehicle's
    queue_dropped: int = 0
    callback_errors: int = 0
    packets_out: int = 0
    bytes_out: int = 0
    send_dropped: int = 0  # no peer yet, transport closed or socket error
    socket_errors: int = 0
    per_type: dict[str, int] = field(default_factory=dict)

    def snapshot(self) -> dict[str, Any]:
        """A plain, JSON-ready copy (for status telemetry)."""
        out: dict[str, Any] = {k: v for k, v in self.__dict__.items() if k != "per_type"}
        out["per_type"] = dict(self.per_type)
        return out


class MavlinkEndpoint(asyncio.DatagramProtocol):
    """One MAVLink 2 UDP endpoint: parse, filter, count, queue and send. Open with :meth:`open`."""

    def __init__(self, settings: LinkSettings, *, on_message: MessageCallback | None = None,
                 recorder: Recorder | None = None) -> None:
        self.settings = settings
        self.address = EndpointAddress.parse(settings.url)
        self.counters = LinkCounters()
        self.vehicle_sysid = settings.vehicle_sysid
        self.on_message = on_message
        self.recorder = recorder
        self.packet_taps: list[PacketTap] = []
        """More recorders that also want the direction (``autopilot.service.channel_tap``)."""
        self.on_datagram: Callable[[], None] | None = None
        """Called after each datagram has been handled whole (every accepted message's
        ``on_message`` done, or the datagram refused): the service's state-triggered cycle runs
        there."""
        self.mav = SafeSigningMAVLink(None, srcSystem=settings.source_system,
                                      srcComponent=settings.source_component)
        self.mav.robust_parsing = True
        if settings.signing_key is not None:
            self._setup_signing(settings)
        self._transport: asyncio.DatagramTransport | None = None
        self._peer_heard = -math.inf
        self._loop: asyncio.AbstractEventLoop | None = None
        self._queue: collections.deque[MAVLinkMessage] = collections.deque()
        self._queue_event = asyncio.Event()
        self._peer: tuple[str, int] | None = (
            (self.address.host, self.address.port) if self.address.mode == "udpout" else None)
        self._last_warning: dict[str, float] = {}
        self.closed = asyncio.Event()

    # ----------------------------------------------------------------- life cycle
    @classmethod
    async def open(cls, settings: LinkSettings, *, on_message: MessageCallback | None = None,
                   recorder: Recorder | None = None) -> MavlinkEndpoint:
        """Create the UDP socket (bind for udpin, ephemeral for udpout) and return the endpoint."""
        endpoint = cls(settings, on_message=on_message, recorder=recorder)
        loop = asyncio.get_running_loop()
        addr = endpoint.address
        if addr.mode == "udpin":
            transport, _ = await loop.create_datagram_endpoint(lambda: endpoint,
                                                               local_addr=(addr.host, addr.port))
        else:
            transport, _ = await loop.create_datagram_endpoint(lambda: endpoint,
                                                               remote_addr=(addr.host, addr.port))
        endpoint._transport = transport
        sock = transport.get_extra_info("socket")
        if sock is not None:
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, settings.receive_buffer)
            except OSError as exc:
                log.warning("cannot set SO_RCVBUF to %d: %s", settings.receive_buffer, exc)
        return endpoint

    @property
    def local_address(self) -> tuple[str, int]:
        """The bound (host, port): with port 0 in a udpin URL, this is the port the OS chose."""
        if self._transport is None:
            raise LinkError("endpoint is not open")
        host, port = self._transport.get_extra_info("sockname")[:2]
        return host, port

    @property
    def peer(self) -> tuple[str, int] | None:
        """Where :meth:`send` goes: the udpout remote, or (udpin) the vehicle's last source address."""
        return self._peer

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if self._transport is not None:
            self._transport.close()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = transport  # type: ignore[assignment]
        self._loop = asyncio.get_running_loop()

    def connection_lost(self, exc: Exception | None) -> None:
        self._transport = None
        self.closed.set()
        self._queue_event.set()

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable on a udpout socket when the vehicle is not (yet) listening.
        self.counters.socket_errors += 1
        self._warn("socket", "MAVLink socket error on %s: %s", self.settings.url, exc)

    # ----------------------------------------------------------------- receive
    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        """Parse one datagram, then ``on_datagram``; never raises (a bug in a callback is
        counted and logged)."""
        self._datagram(data, addr)
        if self.on_datagram is not None:
            try:
                self.on_datagram()
            except Exception:
                self.counters.callback_errors += 1
                log.exception("MAVLink datagram callback failed")

    def _datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        c = self.counters
        c.datagrams_in += 1
        c.bytes_in += len(data)
        if len(data) > self.settings.max_datagram:
            c.oversized += 1
            c.bad_packets += 1
            return
        if not data or data[0] not in _MARKERS:
            c.bad_prefix += 1
            c.bad_packets += 1
            return
        if self._foreign_single_packet(data):
            c.wrong_sysid += 1
            self._warn("sysid", "dropping MAVLink from sysid %d (vehicle is %s; %d dropped so far)",
                       data[5] if data[0] == mavlink2.PROTOCOL_MARKER_V2 else data[3],
                       self.vehicle_sysid, c.wrong_sysid)
            return
        messages: list[MAVLinkMessage] = []
        try:
            framed = self._whole_packets(data)
            messages = self._parse_robust(data) if framed is None else framed
        except Exception as exc:  # pymavlink raising despite robust parsing: count, never crash
            c.bad_packets += 1
            self._warn("parser", "MAVLink parser error: %s", exc)
            self._reset_parser()
        for msg in messages:
            self._accept(msg, addr)

    def _whole_packets(self, data: bytes) -> list[MAVLinkMessage] | None:
        """The datagram's messages when it is exactly a run of whole MAVLink 2 packets (what
        ArduSub, a router and the SITL send): each packet framed from its header and given to
        pymavlink's ``decode`` (CRC, signature, payload: the same checks as its parser, without the
        byte-at-a-time framing, about a fifth of a state datagram's parse); a packet ``decode``
        refuses becomes the BAD_DATA message the parser makes of it. None for anything else (a
        MAVLink 1 packet, bytes between packets, a truncated tail, unknown incompat flags): the
        parser then takes the whole datagram (:meth:`_parse_robust`)."""
        bounds: list[tuple[int, int]] = []
        i, end = 0, len(data)
        while i < end:   # the framing first, whole: decoding has effects (signing's replay state)
            if end - i < _V2_MIN_PACKET or data[i] != mavlink2.PROTOCOL_MARKER_V2:
                return None
            flags = data[i + 2]
            if flags & ~mavlink2.MAVLINK_IFLAG_SIGNED:
                return None
            size = _v2_packet_size(data, i)
            if i + size > end:
                return None
            bounds.append((i, i + size))
            i += size
        out: list[MAVLinkMessage] = []
        decode = self.mav.decode
        for start, stop in bounds:
            packet = bytearray(data[start:stop])
            try:
                out.append(decode(packet))
            except mavlink2.MAVError as exc:
                out.append(mavlink2.MAVLink_bad_data(packet, exc.message))
        return out

    def _parse_robust(self, data: bytes) -> list[MAVLinkMessage]:
        """pymavlink's robust parser over one datagram (a truncated tail is counted and
        dropped); the parser is reset after it."""
        messages = self.mav.parse_buffer(data) or []
        if self.mav.buf_len() > 0:
            self.counters.truncated += 1
            self.counters.bad_packets += 1
        self._reset_parser()
        return messages

    RELOCK_AFTER_S = 10.0
    """udpin, unsigned: after this long without a packet from the locked vehicle address, the
    next vehicle packet from any address may take the lock (a vehicle restarted elsewhere)."""

    def _source_allowed(self, addr: tuple[str, int]) -> bool:
        """udpin: the first vehicle address heard is locked; another one is refused unless the
        link is signed (its packets then prove who sent them) or the locked one has been silent
        for :attr:`RELOCK_AFTER_S`."""
        if self._peer is None or addr == self._peer or self.settings.signing_key is not None:
            return True
        return time.monotonic() - self._peer_heard > self.RELOCK_AFTER_S

    def _foreign_single_packet(self, data: bytes) -> bool:
        """True when ``data`` is exactly one packet whose header names another system.

        Checked on the header alone (no CRC, no parse), so a flood from another system costs the
        loop next to nothing; a datagram holding several packets goes through the parser.
        """
        if self.vehicle_sysid is None:
            return False
        if data[0] == mavlink2.PROTOCOL_MARKER_V2:
            if len(data) < 10:
                return False
            size = _v2_packet_size(data, 0)
            sysid = data[5]
        else:
            if len(data) < 6:
                return False
            size, sysid = 8 + data[1], data[3]
        return size == len(data) and sysid != self.vehicle_sysid

    def _accept(self, msg: MAVLinkMessage, addr: tuple[str, int]) -> None:
        c = self.counters
        msg_id = msg.get_msgId()
        if msg_id == mavlink2.MAVLINK_MSG_ID_BAD_DATA:
            self._count_bad(msg)
            return
        if msg_id == mavlink2.MAVLINK_MSG_ID_UNKNOWN:
            c.unknown_type += 1
            c.bad_packets += 1
            return
        sysid = msg.get_srcSystem()
        if self.vehicle_sysid is not None and sysid != self.vehicle_sysid:
            c.wrong_sysid += 1
            self._warn("sysid", "dropping MAVLink from sysid %d (vehicle is %d; %d dropped so far)",
                       sysid, self.vehicle_sysid, c.wrong_sysid)
            return
        if self.address.mode == "udpin" and not self._source_allowed(addr):
            c.foreign_source += 1
            self._warn("source", "dropping MAVLink from %s:%d: locked to the vehicle at %s:%d "
                       "(unsigned link; %d dropped so far)", *addr, *(self._peer or ("?", 0)),
                       c.foreign_source)
            return
        c.packets_in += 1
        if self.recorder is not None or self.packet_taps:
            raw_in = bytes(msg.get_msgbuf())
            if self.recorder is not None:
                self.recorder.write(raw_in)
            for tap in self.packet_taps:
                tap(raw_in, True)
        name = msg.get_type()
        c.per_type[name] = c.per_type.get(name, 0) + 1
        if self.address.mode == "udpin":
            self._peer = addr
            self._peer_heard = time.monotonic()
        if self.on_message is not None:
            try:
                self.on_message(msg)
            except Exception:
                c.callback_errors += 1
                log.exception("MAVLink message callback failed on %s", name)
            return
        if len(self._queue) >= self.settings.queue_size:
            self._queue.popleft()
            c.queue_dropped += 1
        self._queue.append(msg)
        self._queue_event.set()

    def _count_bad(self, msg: MAVLinkMessage) -> None:
        c = self.counters
        reason = str(getattr(msg, "reason", ""))
        if reason == "Invalid signature":
            data = getattr(msg, "data", b"")
            signed = (len(data) > 2 and data[0] == mavlink2.PROTOCOL_MARKER_V2
                      and data[2] & mavlink2.MAVLINK_IFLAG_SIGNED)
            if signed:
                c.bad_signature += 1
            else:
                c.unsigned += 1
            self._warn("signing", "refused %s MAVLink packet (%d unsigned, %d bad signature)",
                       "badly signed" if signed else "unsigned", c.unsigned, c.bad_signature)
            return
        c.bad_packets += 1
        if "CRC" in reason:
            c.bad_crc += 1
        elif "prefix" in reason:
            c.bad_prefix += 1

    def _reset_parser(self) -> None:
        mav = self.mav
        if mav.buf_index or mav.buf:
            mav.buf = bytearray()
            mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False

    async def recv(self, timeout: float | None = None) -> MAVLinkMessage | None:
        """The oldest queued message; ``None`` after ``timeout`` seconds or when closed."""
        while not self._queue:
            if self._transport is None and self.closed.is_set():
                return None
            self._queue_event.clear()
            try:
                await asyncio.wait_for(self._queue_event.wait(), timeout)
            except asyncio.TimeoutError:
                return None
        return self._queue.popleft()

    def drain(self) -> list[MAVLinkMessage]:
        """Every queued message, oldest first, emptying the queue (for a fixed-rate loop)."""
        out = list(self._queue)
        self._queue.clear()
        return out

    # ----------------------------------------------------------------- send
    def send(self, msg: MAVLinkMessage) -> bool:
        """Pack (with our ids, sequence and signature) and send; False when it was dropped.

        Never blocks (asyncio buffers the datagram if the socket is busy) and never raises for
        a network condition: no peer yet (udpin before the vehicle spoke) or a closed transport is
        counted in ``send_dropped``. Call on the event loop thread.
        """
        try:
            raw = msg.pack(self.mav)
        except Exception as exc:  # a field out of range for its wire type: a caller bug
            self.counters.send_dropped += 1
            self._warn("pack", "cannot pack %s: %s", msg.get_type(), exc)
            return False
        self.mav.seq = (self.mav.seq + 1) % 256
        return self.send_bytes(raw)

    def send_bytes(self, raw: bytes) -> bool:
        """Send already packed MAVLink bytes to the peer; False (counted) when dropped."""
        transport, peer = self._transport, self._peer
        if transport is None or transport.is_closing() or peer is None:
            self.counters.send_dropped += 1
            return False
        try:
            if self.address.mode == "udpout":
                transport.sendto(raw)
            else:
                transport.sendto(raw, peer)
        except OSError as exc:
            self.counters.send_dropped += 1
            self._warn("send", "MAVLink send failed: %s", exc)
            return False
        self.counters.packets_out += 1
        self.counters.bytes_out += len(raw)
        if self.recorder is not None:
            self.recorder.write(raw)
        for tap in self.packet_taps:
            tap(raw, False)
        return True

    def send_threadsafe(self, msg: MAVLinkMessage) -> None:
        """Schedule :meth:`send` on the endpoint's event loop from any thread."""
        if self._loop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(self.send, msg)
        else:
            self.counters.send_dropped += 1

    # ----------------------------------------------------------------- helpers
    def _setup_signing(self, settings: LinkSettings) -> None:
        assert settings.signing_key is not None
        allowed: Collection[int] = frozenset(
            getattr(mavlink2, f"MAVLINK_MSG_ID_{name}") for name in settings.allow_unsigned)
        setup_signing(self.mav, settings.signing_key, timestamp=signing_timestamp_now(),
                      link_id=settings.link_id, sign_outgoing=settings.sign_outgoing,
                      allow_unsigned=allowed)

    def _warn(self, topic: str, fmt: str, *args: object) -> None:
        """Log a warning at most once per 5 s per topic, so a flood cannot flood the log."""
        now = time.monotonic()
        if now - self._last_warning.get(topic, -_WARN_INTERVAL_S) >= _WARN_INTERVAL_S:
            self._last_warning[topic] = now
            log.warning(fmt, *args)

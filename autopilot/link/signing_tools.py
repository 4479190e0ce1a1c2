"""MAVLink 2 signing made easy: make a key, install it on the vehicle and in the service config.

``uuv-autopilot keygen [--out FILE]`` (:mod:`autopilot.link.keygen_cli`): 32 random bytes
(``secrets``) as 64 hex digits; a file is created with mode 0600 and never overwritten without
``--force``.

``uuv-autopilot setup-signing --key-file FILE [--url udpout:HOST:PORT] [--config service.yaml]``
(this module's :func:`run`): over a link you trust (a tether on the bench, USB, a direct cable),
sends the vehicle a SETUP_SIGNING message as MAVProxy's ``signing setup`` does: target
system/component, the 32-byte secret key and ``initial_timestamp`` in 10 us units since
2015-01-01 00:00:00 UTC (``autopilot.ardusub.signing``). ArduPilot stores the key and signs from
then on (``GCS_MAVLINK::handle_setup_signing``, ``libraries/GCS_MAVLink/GCS_Signing.cpp``); it
sends no ACK, so this tool confirms by waiting for a HEARTBEAT signed with the new key (and
resends SETUP_SIGNING each second until then). ArduPilot refuses it while armed. The key then goes
into the service config as ``mavlink.signing.key_hex`` (:func:`write_key_to_config`: a targeted
text edit that keeps the file's comments, mode set to 0600), or the YAML snippet is printed.

SETUP_SIGNING carries the key in clear: anyone who hears it learns it. Use a link nobody else
can hear, once.
"""

from __future__ import annotations

import argparse
import os
import re
import secrets
import select
import socket
import sys
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.ardusub.identity import GCS_SYSID_DEFAULT
from autopilot.ardusub.signing import (
    KEY_BYTES,
    SafeSigningMAVLink,
    setup_signing,
    signing_timestamp_now,
)
from autopilot.config import load_yaml
from autopilot.link.transport import EndpointAddress, LinkError

KEY_HEX_RE = re.compile(r"^[0-9a-fA-F]{64}$")
GCS_COMPONENT = 190   # MAV_COMP_ID_MISSIONPLANNER, as a ground station


# ------------------------------------------------------------------------------------ keys

def new_key() -> bytes:
    """32 random bytes from the OS's CSPRNG."""
    return secrets.token_bytes(KEY_BYTES)


def parse_key_hex(text: str) -> bytes:
    """A 32-byte key from 64 hex digits (surrounding whitespace ignored); ValueError otherwise."""
    text = text.strip()
    if not KEY_HEX_RE.match(text):
        raise ValueError("a signing key is 64 hexadecimal digits (32 bytes)")
    return bytes.fromhex(text)


def read_key_file(path: str | os.PathLike[str]) -> bytes:
    """The key of a ``keygen`` file (first line, 64 hex digits)."""
    lines = Path(path).read_text(encoding="ascii").splitlines()
    return parse_key_hex(lines[0] if lines else "")


def write_key_file(path: str | os.PathLike[str], key: bytes, *, force: bool = False) -> None:
    """Write ``key`` as 64 hex digits and a newline, mode 0600 from creation (never readable by
    others, even for a moment); an existing file is kept unless ``force``."""
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if force else os.O_EXCL)
    fd = os.open(path, flags, 0o600)
    try:
        os.fchmod(fd, 0o600)  # an existing file (force) gets the mode too
        os.write(fd, (key.hex() + "\n").encode("ascii"))
    finally:
        os.close(fd)


# ------------------------------------------------------------------------- service config

def yaml_snippet(key: bytes) -> str:
    """The service.yaml lines that turn signing on with ``key``."""
    return f"mavlink:\n  signing:\n    key_hex: \"{key.hex()}\"\n"


def write_key_to_config(path: str | os.PathLike[str], key: bytes) -> None:
    """Set ``mavlink.signing.key_hex`` in a service.yaml, keeping its comments and layout.

    A ``signing:`` entry of the ``mavlink`` section (a block or a flow mapping, commented out or
    not) is replaced by ``signing: {key_hex: ...}`` at the section's indentation; without one, the
    line is added right after ``mavlink:``. The result is parsed back and checked; the file's mode
    becomes 0600 (it now holds a secret). ValueError when the file has no top-level ``mavlink:``
    (then print :func:`yaml_snippet` instead)."""
    p = Path(path)
    lines = p.read_text(encoding="utf-8").splitlines(keepends=True)
    start = next((i for i, line in enumerate(lines) if re.match(r"^mavlink:\s*(#.*)?$", line)), None)
    if start is None:
        raise ValueError(f"{p}: no top-level 'mavlink:' section to put the key in")
    end = next((i for i in range(start + 1, len(lines))
                if lines[i].strip() and not lines[i].startswith((" ", "\t", "#"))), len(lines))
    body = [i for i in range(start + 1, end) if lines[i].strip() and not lines[i].lstrip().startswith("#")]
    indent = (re.match(r"^\s*", lines[body[0]]).group(0) if body else "  ")  # type: ignore[union-attr]
    new_line = f"{indent}signing: {{key_hex: \"{key.hex()}\"}}\n"  # quoted: digits alone read as a number
    found = None
    for i in range(start + 1, end):
        if re.match(rf"^{indent}#?\s*signing:", lines[i]):
            found = i
            break
    if found is None:
        lines.insert(start + 1, new_line)
    else:
        stop = found + 1
        if not lines[found].lstrip().startswith("#"):  # a block under it: the deeper-indented lines
            while (stop < end and lines[stop].strip()
                   and len(lines[stop]) - len(lines[stop].lstrip()) > len(indent)):
                stop += 1
        lines[found:stop] = [new_line]
    text = "".join(lines)
    tmp = p.with_name(p.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    data = load_yaml(tmp)
    got = ((data.get("mavlink") or {}).get("signing") or {}).get("key_hex")
    if str(got) != key.hex():
        tmp.unlink()
        raise ValueError(f"{p}: could not place mavlink.signing.key_hex safely; add it by hand")
    os.replace(tmp, p)
    os.chmod(p, 0o600)


# ----------------------------------------------------------------------- SETUP_SIGNING

class _UdpLink:
    """A plain UDP socket speaking to one vehicle (``udpout``: we talk first; ``udpin``: we bind
    and answer whoever talks to us)."""

    def __init__(self, url: str) -> None:
        self.address = EndpointAddress.parse(url)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.peer: tuple[str, int] | None = None
        if self.address.mode == "udpin":
            self.sock.bind((self.address.host, self.address.port))
        else:
            self.sock.bind(("0.0.0.0" if self.address.host not in ("127.0.0.1", "localhost")
                            else "127.0.0.1", 0))
            self.peer = (self.address.host, self.address.port)

    def write(self, data: bytes) -> None:
        if self.peer is not None:
            self.sock.sendto(data, self.peer)

    def receive(self, timeout: float) -> list[bytes]:
        out = []
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            ready, _, _ = select.select([self.sock], [], [], left)
            if not ready:
                break
            data, addr = self.sock.recvfrom(65535)
            if self.address.mode == "udpin" and self.peer is None:
                self.peer = addr
            out.append(data)
            left = 0.0
        return out

    def close(self) -> None:
        self.sock.close()


def install_key_on_vehicle(url: str, key: bytes, *, target_system: int = 1, target_component: int = 1,
                           source_system: int = GCS_SYSID_DEFAULT, old_key: bytes | None = None,
                           timeout: float = 10.0, log: Any = None) -> bool:
    """Send SETUP_SIGNING with ``key`` to the vehicle on ``url`` until a HEARTBEAT from
    ``target_system`` arrives signed with ``key`` (True), or ``timeout`` s pass (False).
    ``old_key``: the key the vehicle signs with now, if any (then the message is signed with it:
    a signed vehicle refuses an unsigned SETUP_SIGNING)."""
    say = log or (lambda text: None)
    link = _UdpLink(url)
    tx = SafeSigningMAVLink(link, srcSystem=source_system, srcComponent=GCS_COMPONENT)
    rx_new = SafeSigningMAVLink(None, srcSystem=source_system, srcComponent=GCS_COMPONENT)
    rx_new.robust_parsing = True
    setup_signing(rx_new, key, timestamp=signing_timestamp_now(), allow_unsigned=None)
    if old_key is not None:
        setup_signing(tx, old_key, timestamp=signing_timestamp_now())
    rx_any = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=GCS_COMPONENT)
    rx_any.robust_parsing = True
    armed = False
    try:
        end = time.monotonic() + timeout
        last_send = -1.0
        while time.monotonic() < end:
            if time.monotonic() - last_send >= 1.0:
                last_send = time.monotonic()
                tx.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                if link.peer is not None:
                    tx.setup_signing_send(target_system, target_component, list(key),
                                          signing_timestamp_now())
                    say(f"SETUP_SIGNING sent to {target_system}/{target_component}")
            for data in link.receive(0.1):
                for msg in rx_new.parse_buffer(data) or []:
                    if (msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == target_system
                            and msg.get_signed()):
                        return True
                rx_any.buf = bytearray()
                rx_any.buf_index = 0
                for msg in rx_any.parse_buffer(data) or []:
                    if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == target_system:
                        armed = bool(msg.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
                    elif msg.get_type() == "STATUSTEXT":
                        say(f"vehicle says: {msg.text}")
                rx_new.buf = bytearray()
                rx_new.buf_index = 0
        if armed:
            say("the vehicle is armed: ArduPilot will not set up signing while armed; disarm first")
        return False
    finally:
        link.close()


# ------------------------------------------------------------------------------ CLI

def _load_key(args: argparse.Namespace) -> bytes:
    if args.key_file:
        return read_key_file(args.key_file)
    env = os.environ.get("UUV_SIGNING_KEY")
    if env:
        return parse_key_hex(env)
    raise ValueError("give --key-file FILE (from uuv-autopilot keygen) or $UUV_SIGNING_KEY")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--key-file", metavar="FILE", help="the key (uuv-autopilot keygen --out FILE)")
    parser.add_argument("--url", default="udpout:127.0.0.1:14550",
                        help="the vehicle's MAVLink endpoint, over a link you trust (default %(default)s)")
    parser.add_argument("--target-system", type=int, default=1, help="the vehicle's sysid (default 1)")
    parser.add_argument("--target-component", type=int, default=1, help="its component (default 1)")
    parser.add_argument("--source-system", type=int, default=GCS_SYSID_DEFAULT,
                        help="our sysid (default %(default)s)")
    parser.add_argument("--old-key-file", metavar="FILE",
                        help="the key the vehicle signs with now (re-keying a signed vehicle)")
    parser.add_argument("--config", metavar="YAML", help="also write mavlink.signing.key_hex into this "
                        "service config (comments kept, mode 0600)")
    parser.add_argument("--print-yaml", action="store_true",
                        help="print the service.yaml snippet (contains the key) instead of writing it")
    parser.add_argument("--no-vehicle", action="store_true",
                        help="only write/print the service config: the vehicle already has the key")
    parser.add_argument("--timeout", type=float, default=10.0, help="s to wait for the vehicle")


def run(args: argparse.Namespace) -> int:
    try:
        key = _load_key(args)
        old = read_key_file(args.old_key_file) if args.old_key_file else None
        EndpointAddress.parse(args.url)
    except (OSError, ValueError, LinkError) as exc:
        print(f"setup-signing: {exc}", file=sys.stderr)
        return 2
    if not args.no_vehicle:
        ok = install_key_on_vehicle(args.url, key, target_system=args.target_system,
                                    target_component=args.target_component,
                                    source_system=args.source_system, old_key=old, timeout=args.timeout,
                                    log=lambda text: print(f"setup-signing: {text}", file=sys.stderr))
        if not ok:
            print(f"setup-signing: no HEARTBEAT signed with the new key from system "
                  f"{args.target_system} on {args.url} within {args.timeout:g} s", file=sys.stderr)
            return 1
        print(f"setup-signing: the vehicle (system {args.target_system}) signs with the new key")
    if args.config:
        try:
            write_key_to_config(args.config, key)
        except (OSError, ValueError) as exc:
            print(f"setup-signing: {exc}\nadd this to the service config:\n", file=sys.stderr)
            sys.stderr.write(yaml_snippet(key))
            return 1
        print(f"setup-signing: mavlink.signing.key_hex set in {args.config} (mode 0600)")
    elif args.print_yaml:
        sys.stdout.write(yaml_snippet(key))
    else:
        print("setup-signing: now set mavlink.signing.key_hex in the service config "
              "(--config FILE writes it, --print-yaml prints it)")
    return 0


__all__ = ["install_key_on_vehicle", "new_key", "parse_key_hex", "read_key_file", "write_key_file",
           "write_key_to_config", "yaml_snippet"]

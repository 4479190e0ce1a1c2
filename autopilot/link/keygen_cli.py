"""``uuv-autopilot keygen [--out FILE] [--force]``: a new MAVLink 2 signing key.

32 random bytes (``secrets``) as 64 hexadecimal digits: printed on stdout, or written to FILE
(mode 0600 from creation; an existing file is kept unless ``--force``). Then install it with
``uuv-autopilot setup-signing --key-file FILE`` (``autopilot.link.signing_tools``) and start the
SITL with ``sim --signing-key $(cat FILE)``.
"""

from __future__ import annotations

import argparse
import sys

from autopilot.link.signing_tools import new_key, write_key_file


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", metavar="FILE", help="write the key to FILE (mode 0600) instead of stdout")
    parser.add_argument("--force", action="store_true", help="overwrite FILE if it exists")


def run(args: argparse.Namespace) -> int:
    key = new_key()
    if args.out is None:
        print(key.hex())
        return 0
    try:
        write_key_file(args.out, key, force=args.force)
    except FileExistsError:
        print(f"keygen: {args.out} exists (keep it, or --force to replace it)", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"keygen: {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(f"keygen: new signing key in {args.out} (mode 0600)", file=sys.stderr)
    return 0

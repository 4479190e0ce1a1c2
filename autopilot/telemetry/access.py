"""Who may command the vehicle over Zenoh, and how often: the operator channel's access control.

Every operator command (``autopilot.core.modes.COMMANDS``: pause, resume, engage,
clear_geofence, arm, disarm) changes the vehicle's state, so commands are obeyed only from
*authenticated* principals, by Zenoh's own mechanisms:

- **user/password** (``telemetry.usrpwd`` with a ``dictionary_file`` of ``user:password`` lines;
  Zenoh refuses a transport whose peer does not log in), command keys for the
  ``telemetry.operators`` user names;
- **mutual TLS** (``telemetry.tls`` with ``enable_mtls: true`` and a ``tls/`` listen endpoint),
  command keys for the certificates whose common name is in ``telemetry.operator_certs``.

Each operator has a command key of its own, ``<prefix>/command/<name>`` (the user name or the
certificate's common name). From these the service generates Zenoh's ``access_control``
(:func:`acl_config`): default ``deny``; anyone who got a transport up may subscribe to and query
the telemetry under ``<prefix>/**``, receive what the service publishes, and put a *request* on
``<prefix>/command``; only operator ``<name>`` may ``put`` on ``<prefix>/command/<name>``. So the
key a command arrives on names an authenticated principal. Requests on ``<prefix>/command`` (a
viewer's, or anyone's when no operators are configured) are never obeyed: each is answered with
a refusal event (rate limited like the rest). Without operators and the credentials that name
them, no operator key is served and the service says so at start.

Independently of who sends them, commands are rate limited by a :class:`TokenBucket`
(``telemetry.command_rate`` per second, ``telemetry.command_burst``) applied in the Zenoh
callback thread before anything is decoded or handed to the event loop.

Zenoh facts (eclipse-zenoh 1.10; zenoh.io/docs/manual/access-control and
zenoh.io/docs/manual/user-password; checked on loopback in ``tests/test_operator_auth.py``):
the ACL has ``enabled``, ``default_permission``, ``rules`` (``id``, ``permission``, ``flows``,
``messages``, ``key_exprs``), ``subjects`` (``id`` plus any of ``usernames``,
``cert_common_names``, ``interfaces``, ...; a subject with no attribute matches every remote) and
``policies`` (``rules``, ``subjects``). With a ``dictionary_file`` set, a peer without valid
credentials cannot open a transport to the service at all.
"""

from __future__ import annotations

import os
import stat
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

DEFAULT_COMMAND_RATE = 5.0      # commands/s, sustained
DEFAULT_COMMAND_BURST = 10      # commands at once

#: The ACL message kinds that let a remote read what the service publishes (eclipse-zenoh 1.x).
READ_MESSAGES = ("declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token",
                 "liveliness_query", "declare_liveliness_subscriber")


@dataclass(frozen=True)
class CommandAccess:
    """Who may command (each operator on ``<prefix>/command/<name>``) and how often.

    ``operators``: usrpwd user names; ``operator_certs``: TLS certificate common names (mutual
    TLS); ``usrpwd_dictionary`` / ``mtls``: whether the session config actually authenticates
    those principals (set by :func:`command_access_from_section`). ``rate`` (commands/s) and
    ``burst``: the token bucket."""

    operators: tuple[str, ...] = ()
    operator_certs: tuple[str, ...] = ()
    usrpwd_dictionary: bool = False
    mtls: bool = False
    rate: float = DEFAULT_COMMAND_RATE
    burst: int = DEFAULT_COMMAND_BURST

    @property
    def served(self) -> bool:
        """Whether the command key is served: some operator can be authenticated."""
        return bool((self.operators and self.usrpwd_dictionary)
                    or (self.operator_certs and self.mtls))

    @property
    def served_operators(self) -> tuple[str, ...]:
        """The usrpwd operators whose command keys are served (authenticated by the dictionary)."""
        return self.operators if self.usrpwd_dictionary else ()

    @property
    def served_certs(self) -> tuple[str, ...]:
        """The certificate operators whose command keys are served (authenticated by mutual TLS)."""
        return self.operator_certs if self.mtls else ()

    @property
    def principals(self) -> tuple[str, ...]:
        """Every operator name with a served command key ``<prefix>/command/<name>``."""
        return tuple(dict.fromkeys(self.served_operators + self.served_certs))

    @property
    def reason(self) -> str:
        """Why the command key is (not) served, for the log and the status."""
        if self.served:
            who = [f"user {u}" for u in self.operators if self.usrpwd_dictionary]
            who += [f"certificate {c}" for c in self.operator_certs if self.mtls]
            return f"operators: {', '.join(who)}; {self.rate:g}/s, burst {self.burst}"
        return ("no operator credentials configured (telemetry.operators with usrpwd.dictionary_file, "
                "or telemetry.operator_certs with mutual TLS): no operator command key is served, "
                "commands on <prefix>/command are refused")


def is_key_chunk(name: str) -> bool:
    """``name`` can stand as one chunk of a Zenoh key expression (an operator's command key)."""
    return bool(name) and not any(c in name for c in "/*$?# \t\r\n")


def read_dictionary_users(path: str) -> list[str]:
    """The user names of a Zenoh usrpwd dictionary file (``user:password`` lines)."""
    users = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        line = line.strip()
        if line and not line.startswith("#") and ":" in line:
            users.append(line.split(":", 1)[0])
    return users


def command_access_from_section(section: Any, usrpwd: dict[str, Any] | None,
                                tls: dict[str, Any] | None, listen: tuple[str, ...],
                                access_control: dict[str, Any] | None) -> CommandAccess:
    """Take ``operators``, ``operator_certs``, ``command_rate`` and ``command_burst`` from the
    ``telemetry`` section (an ``autopilot.config.Section``) and check them against the
    credentials configured (``usrpwd``, ``tls``, ``listen``): errors name the file and key."""
    def names(key: str) -> tuple[str, ...]:
        values = section.take_list(key, [])
        if not all(isinstance(v, str) and v and v.strip() == v for v in values):
            raise section.error(key, f"expected a list of non-empty names, got {values!r}")
        bad = [v for v in values if not is_key_chunk(v)]
        if bad:
            raise section.error(key, f"a name becomes a Zenoh key chunk (<prefix>/command/<name>): "
                                f"no '/', '*', '$', '?', '#' or spaces; got {', '.join(map(repr, bad))}")
        return tuple(values)

    operators = names("operators")
    operator_certs = names("operator_certs")
    rate = section.take_float("command_rate", DEFAULT_COMMAND_RATE, min=0.1, max=1000.0)
    burst = section.take_int("command_burst", DEFAULT_COMMAND_BURST, min=1, max=10_000)
    dictionary = False
    if operators:
        path = (usrpwd or {}).get("dictionary_file")
        if not isinstance(path, str) or not path:
            raise section.error("operators", "operators log in with user/password: set "
                                "telemetry.usrpwd.dictionary_file (user:password lines)")
        try:
            known = read_dictionary_users(path)
            mode = os.stat(path).st_mode
        except OSError as exc:
            raise section.error("usrpwd", f"dictionary_file {path!r}: {exc.strerror or exc}") from None
        missing = [u for u in operators if u not in known]
        if missing:
            raise section.error("operators", f"not in dictionary_file {path!r}: {', '.join(missing)}")
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            raise section.error("usrpwd", f"dictionary_file {path!r} is readable by others "
                                f"(mode {stat.S_IMODE(mode):o}); chmod 600 it")
        dictionary = True
    mtls = False
    if operator_certs:
        if not (tls or {}).get("enable_mtls"):
            raise section.error("operator_certs", "operator certificates need mutual TLS: set "
                                "telemetry.tls.enable_mtls: true (and the CA, cert and key files)")
        if not any(ep.startswith("tls/") for ep in listen):
            raise section.error("operator_certs", "operator certificates need a tls/HOST:PORT "
                                "endpoint in telemetry.listen")
        mtls = True
    if access_control is not None and (operators or operator_certs):
        raise section.error("access_control", "the service generates access_control from "
                            "operators/operator_certs; give one or the other")
    return CommandAccess(operators, operator_certs, dictionary, mtls, rate, burst)


def acl_config(prefix: str, access: CommandAccess) -> dict[str, Any]:
    """Zenoh's ``access_control`` for ``access``: default deny; every authenticated remote may
    read ``<prefix>/**`` and put a request on ``<prefix>/command``; operator ``<name>`` alone may
    put on ``<prefix>/command/<name>`` (one rule, subject and policy per operator)."""
    telemetry = f"{prefix}/**"
    rules: list[dict[str, Any]] = [
        {"id": "read-telemetry", "permission": "allow", "flows": ["ingress", "egress"],
         "messages": list(READ_MESSAGES), "key_exprs": [telemetry]},
        {"id": "receive-telemetry", "permission": "allow", "flows": ["egress"],
         "messages": ["put", "delete"], "key_exprs": [telemetry]},
        {"id": "command-requests", "permission": "allow", "flows": ["ingress"],
         "messages": ["put"], "key_exprs": [f"{prefix}/command"]},
    ]
    subjects: list[dict[str, Any]] = [{"id": "anyone"}]
    policies: list[dict[str, Any]] = [{"rules": ["read-telemetry", "receive-telemetry", "command-requests"],
                                       "subjects": ["anyone"]}]
    principals = [("usernames", name) for name in access.served_operators]
    principals += [("cert_common_names", name) for name in access.served_certs]
    for i, (attribute, name) in enumerate(principals):
        rules.append({"id": f"operator-{i}", "permission": "allow", "flows": ["ingress"],
                      "messages": ["put"], "key_exprs": [f"{prefix}/command/{name}"]})
        subjects.append({"id": f"operator-{i}", attribute: [name]})
        policies.append({"rules": [f"operator-{i}"], "subjects": [f"operator-{i}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


class TokenBucket:
    """``rate`` tokens per second up to ``burst``; :meth:`take` is thread-safe and never blocks."""

    def __init__(self, rate: float, burst: int, clock: Any = time.monotonic) -> None:
        if rate <= 0 or burst < 1:
            raise ValueError("token bucket: rate > 0 and burst >= 1")
        self.rate = float(rate)
        self.burst = float(burst)
        self._clock = clock
        self._tokens = float(burst)
        self._last = clock()
        self._lock = threading.Lock()

    def take(self) -> bool:
        """One token if there is one (True), else False."""
        with self._lock:
            now = self._clock()
            self._tokens = min(self.burst, self._tokens + (now - self._last) * self.rate)
            self._last = now
            if self._tokens >= 1.0:
                self._tokens -= 1.0
                return True
            return False


__all__ = ["DEFAULT_COMMAND_BURST", "DEFAULT_COMMAND_RATE", "READ_MESSAGES", "CommandAccess",
           "TokenBucket", "acl_config", "command_access_from_section", "read_dictionary_users"]

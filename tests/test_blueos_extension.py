"""The BlueOS extension (docs/blueos.md), checked from the files: there is no Docker engine here.

The `blueos` stage of docker/Dockerfile carries BlueOS's extension labels. BlueOS's Extensions
Manager creates the container from the `permissions` label (a Docker Engine API ContainerCreate
body), and the BlueOS Extensions Repository reads the other labels into its store
(github.com/bluerobotics/BlueOS-Extensions-Repository, README.md and
blueos_repository/extension/extension.py). These tests parse the Dockerfile as Docker does
(line continuations, comments, quotes, ARG expansion) and check the labels against the config
the image runs, the pasteable extension configuration and the docs.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
import yaml

from autopilot.link.transport import EndpointAddress
from autopilot.service.config import ServiceConfig, load_service_config
from autopilot.service.gcs import parse_host_port

ROOT = Path(__file__).resolve().parents[1]
DOCKERFILE = ROOT / "docker" / "Dockerfile"
BLUEOS_DIR = ROOT / "docker" / "blueos"
DOC = ROOT / "docs" / "blueos.md"

REQUIRED_LABELS = ("version", "permissions", "authors", "company", "type", "tags", "readme",
                   "links", "requirements", "description")
EXTENSION_TYPES = {"device-integration", "example", "tool", "theme", "other"}
SEMVER = re.compile(r"^(0|[1-9]\d*)\.(0|[1-9]\d*)\.(0|[1-9]\d*)(-[0-9A-Za-z.-]+)?(\+[0-9A-Za-z.-]+)?$")
# BlueOS's manual-install dialog (core/frontend/src/components/kraken/modals/ExtensionCreationModal.vue)
IDENTIFIER = re.compile(r"^[A-Za-z][A-Za-z0-9]+\.[A-Za-z][A-Za-z0-9]+$")
IMAGE_PART = re.compile(r"^[a-z0-9]+((\.|_|__|-+)[a-z0-9]+)*$")


# --- a small Dockerfile reader ------------------------------------------------------------------

def instructions(text: str) -> list[tuple[str, str]]:
    """(INSTRUCTION, rest) per instruction: continuation lines joined (the backslash and the
    newline removed, as Docker does), comment and blank lines dropped, also inside a continuation."""
    out: list[tuple[str, str]] = []
    parts: list[str] = []
    for raw in text.splitlines():
        stripped = raw.strip()
        if not stripped or stripped.startswith("#"):
            continue
        line = raw.rstrip()
        if line.endswith("\\"):
            parts.append(line[:-1])
            continue
        parts.append(line)
        joined = "".join(parts).strip()
        parts = []
        word, _, rest = joined.partition(" ")
        out.append((word.upper(), rest.strip()))
    assert not parts, "the Dockerfile ends inside a line continuation"
    return out


def _expand(text: str, i: int, env: dict[str, str]) -> tuple[str, int]:
    """The variable at text[i] ('$'): its value and the index after it."""
    m = re.match(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}|\$([A-Za-z_][A-Za-z0-9_]*)", text[i:])
    if m is None:
        return "$", i + 1
    name = m.group(1) or m.group(2)
    assert name in env, f"${name} is not a declared ARG of this stage"
    return env[name], i + m.end()


def words(text: str, env: dict[str, str]) -> list[str]:
    """Split like Docker's shell-word lexer: '...' literal; "..." with \\" \\\\ \\$ escapes and
    $VAR expansion; unquoted with backslash escapes and expansion."""
    out: list[str] = []
    cur: str | None = None
    i = 0
    while i < len(text):
        c = text[i]
        if c.isspace():
            if cur is not None:
                out.append(cur)
                cur = None
            i += 1
            continue
        cur = cur or ""
        if c == "'":
            end = text.index("'", i + 1)
            cur += text[i + 1:end]
            i = end + 1
        elif c == '"':
            i += 1
            while text[i] != '"':
                if text[i] == "\\" and i + 1 < len(text) and text[i + 1] in '"\\$':
                    cur += text[i + 1]
                    i += 2
                elif text[i] == "$":
                    value, i = _expand(text, i, env)
                    cur += value
                else:
                    cur += text[i]
                    i += 1
            i += 1
        elif c == "\\" and i + 1 < len(text):
            cur += text[i + 1]
            i += 2
        elif c == "$":
            value, i = _expand(text, i, env)
            cur += value
        else:
            cur += c
            i += 1
    if cur is not None:
        out.append(cur)
    return out


class Stage:
    def __init__(self, name: str | None, parent: Stage | None) -> None:
        self.name = name
        self.labels: dict[str, str] = dict(parent.labels) if parent else {}
        self.cmd: list[str] | None = parent.cmd if parent else None
        self.entrypoint: list[str] | None = parent.entrypoint if parent else None
        self.user: str = parent.user if parent else "root"
        self.workdir: str = parent.workdir if parent else "/"
        self.copies: list[tuple[str, str]] = []
        self.args: dict[str, str] = {}


def stages(text: str) -> list[Stage]:
    out: list[Stage] = []
    for word, rest in instructions(text):
        if word == "FROM":
            tokens = rest.split()
            name = tokens[2] if len(tokens) >= 3 and tokens[1].upper() == "AS" else None
            parent = next((s for s in out if s.name == tokens[0]), None)
            out.append(Stage(name, parent))
            continue
        stage = out[-1]
        if word == "ARG":
            key, _, default = rest.partition("=")
            stage.args[key.strip()] = default.strip()
        elif word == "LABEL":
            for token in words(rest, stage.args):
                key, sep, value = token.partition("=")
                assert sep, f"LABEL {token!r} is not key=value"
                stage.labels[key] = value
        elif word == "CMD":
            stage.cmd = json.loads(rest)
        elif word == "ENTRYPOINT":
            stage.entrypoint = json.loads(rest)
        elif word == "USER":
            stage.user = rest
        elif word == "WORKDIR":
            stage.workdir = rest
        elif word == "COPY":
            *sources, dest = rest.split()
            stage.copies.extend((s, dest) for s in sources)
    return out


def test_reader_joins_continuations_and_honours_quotes() -> None:
    text = ('FROM x AS a\n# comment\nARG O=me\nLABEL p=\'{\\\n  "A": 1,\\\n# inside\n  "B": "$O"\\\n}\'\n'
            'LABEL q="{\\"u\\": \\"https://h/${O}/r\\"}" r=plain\n')
    (stage,) = stages(text)
    assert json.loads(stage.labels["p"]) == {"A": 1, "B": "$O"}      # single quotes: literal
    assert json.loads(stage.labels["q"]) == {"u": "https://h/me/r"}   # double quotes: expanded
    assert stage.labels["r"] == "plain"


# --- fixtures -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def all_stages() -> list[Stage]:
    return stages(DOCKERFILE.read_text())


@pytest.fixture(scope="module")
def blueos(all_stages: list[Stage]) -> Stage:
    (stage,) = [s for s in all_stages if s.name == "blueos"]
    return stage


@pytest.fixture(scope="module")
def permissions(blueos: Stage) -> dict[str, Any]:
    value = json.loads(blueos.labels["permissions"])   # Kraken reads it with json.loads
    assert isinstance(value, dict)
    return value


def _config_path(blueos: Stage) -> Path:
    """The repo file the image runs with: `run --config X` in CMD, X copied in by COPY."""
    assert blueos.entrypoint == ["uuv-autopilot"]
    assert blueos.cmd is not None and blueos.cmd[0] == "run" and "--config" in blueos.cmd
    in_image = blueos.cmd[blueos.cmd.index("--config") + 1]
    (source,) = [src for src, dest in blueos.copies if dest == in_image]
    return ROOT / source


@pytest.fixture(scope="module")
def config(blueos: Stage) -> ServiceConfig:
    return load_service_config(_config_path(blueos))


def _config_ports(config: ServiceConfig) -> set[str]:
    """Every port the config binds, as Docker writes them ("7448/tcp")."""
    ports = {f"{EndpointAddress.parse(config.link.url).port}/udp"}
    if config.gcs.listen:
        ports.add(f"{parse_host_port(config.gcs.listen)[1]}/udp")
    if config.foxglove is not None:
        ports.add(f"{config.foxglove[1]}/tcp")
    for endpoint in config.telemetry.listen:
        proto, _, address = endpoint.partition("/")
        ports.add(f"{address.rpartition(':')[2]}/{proto}")
    return ports


# --- the labels ---------------------------------------------------------------------------------

def test_every_required_label_is_there(blueos: Stage) -> None:
    missing = [name for name in REQUIRED_LABELS if not blueos.labels.get(name)]
    assert not missing, f"the blueos stage lacks labels {missing}"


def test_version_is_semver_and_the_package_version(blueos: Stage) -> None:
    version = blueos.labels["version"]
    assert SEMVER.match(version), version
    project = re.search(r'^version = "([^"]+)"', (ROOT / "pyproject.toml").read_text(), re.M)
    assert project is not None and version == project.group(1)


def test_permissions_run_on_the_host_network_with_a_persistent_folder(
        permissions: dict[str, Any], config: ServiceConfig) -> None:
    host = permissions["HostConfig"]
    assert host["NetworkMode"] == "host"
    # Docker discards port bindings under host networking: declaring them would mislead.
    assert "PortBindings" not in host
    binds = [b.split(":") for b in host["Binds"]]
    assert all(len(b) in (2, 3) and b[0].startswith("/") and b[1].startswith("/") for b in binds)
    # The recordings land in a bind-mounted folder, so they outlive the container.
    recording = Path(config.recording_dir)
    assert recording.is_absolute()
    assert any(recording == Path(b[1]) or Path(b[1]) in recording.parents for b in binds), binds


def test_declared_ports_match_the_config(permissions: dict[str, Any], config: ServiceConfig) -> None:
    assert set(permissions["ExposedPorts"]) == _config_ports(config)
    assert all(v == {} for v in permissions["ExposedPorts"].values())


def test_the_config_fits_blueos(config: ServiceConfig) -> None:
    mav = EndpointAddress.parse(config.link.url)
    # BlueOS's endpoint sends to the host's loopback: we bind there (docs/blueos.md).
    assert (mav.mode, mav.host) == ("udpin", "127.0.0.1")
    # BlueOS's own router (zenohd) holds 7447; we listen elsewhere and connect to it.
    assert all(not e.endswith(":7447") for e in config.telemetry.listen)
    assert "tcp/127.0.0.1:7447" in config.telemetry.connect
    # Extensions start at boot and are restarted by BlueOS: neither arm nor disarm.
    assert not config.output.arm
    assert not config.output.disarm_on_exit


def test_json_labels_have_blueos_shapes(blueos: Stage) -> None:
    authors = json.loads(blueos.labels["authors"])
    assert authors and all(set(a) == {"name", "email"} and a["name"] for a in authors)
    company = json.loads(blueos.labels["company"])
    assert {"name", "about", "email"} <= set(company) and company["name"]
    links = json.loads(blueos.labels["links"])
    assert links and all(isinstance(v, str) and v.startswith("https://") for v in links.values())
    tags = json.loads(blueos.labels["tags"])
    assert 0 < len(tags) <= 10
    assert all(re.fullmatch(r"[a-z0-9]+(-[a-z0-9]+)*", t) for t in tags), tags
    assert blueos.labels["type"] in EXTENSION_TYPES


def test_requirements_has_blueos_format(blueos: Stage) -> None:
    assert re.fullmatch(r"core >= \d+\.\d+(\.\d+)?", blueos.labels["requirements"])


def test_readme_points_to_a_file_in_the_repo(blueos: Stage) -> None:
    readme = blueos.labels["readme"]
    m = re.fullmatch(r"https://raw\.githubusercontent\.com/[^/]+/[^/]+/\{tag\}/(.+)", readme)
    assert m, f"readme {readme!r}: BlueOS fetches an https URL; {{tag}} becomes the image's tag"
    assert (ROOT / m.group(1)).is_file(), m.group(1)


def test_the_plain_image_is_unchanged(all_stages: list[Stage]) -> None:
    default = all_stages[-1]
    assert default.name is None
    assert not set(REQUIRED_LABELS) & set(default.labels)
    assert default.cmd == ["run"] and default.entrypoint == ["uuv-autopilot"]
    assert default.user == "uuv"
    compose = yaml.safe_load((ROOT / "docker" / "compose.yaml").read_text())
    for service in compose["services"].values():
        assert "target" not in service.get("build", {}), "compose builds the default target"


# --- the files beside it --------------------------------------------------------------------

def test_pasteable_extension_config_matches_the_labels(blueos: Stage, permissions: dict[str, Any]) -> None:
    ext = json.loads((BLUEOS_DIR / "extension.json").read_text())
    assert set(ext) == {"identifier", "name", "docker", "tag", "permissions"}
    assert IDENTIFIER.match(ext["identifier"])
    assert all(IMAGE_PART.match(part) for part in ext["docker"].split("/"))
    assert ext["tag"] == blueos.labels["version"]
    assert ext["permissions"] == permissions
    meta = json.loads((BLUEOS_DIR / "metadata.json").read_text())
    assert set(meta) == {"name", "website", "docker", "description"}
    assert meta["docker"] == ext["docker"] and meta["name"] == ext["name"]
    assert meta["description"] == blueos.labels["description"]


def test_docs_show_the_same_permissions_and_ports(permissions: dict[str, Any], config: ServiceConfig) -> None:
    doc = DOC.read_text()
    blocks = [json.loads(b) for b in re.findall(r"```json\n(.*?)```", doc, re.S)]
    assert permissions in blocks or any(b.get("permissions") == permissions for b in blocks)
    port = EndpointAddress.parse(config.link.url).port
    assert f"127.0.0.1:{port}" in doc or f"127.0.0.1` and port `{port}" in doc
    for name in ("SYSID_MYGCS", "MAV_GCS_SYSID", "JS_GAIN_DEFAULT", "FS_PILOT_TIMEOUT",
                 "RC_OVERRIDE_TIME", "SERVO"):
        assert name in doc, name


def test_readme_and_index_link_the_page() -> None:
    readme = (ROOT / "README.md").read_text()
    docker_section = readme.split("## Docker", 1)[1].split("\n## ", 1)[0]
    assert "docs/blueos.md" in docker_section
    assert "(blueos.md)" in (ROOT / "docs" / "README.md").read_text()


def test_config_has_the_keys_of_the_main_config() -> None:
    """Same sections and keys as config/service.yaml: a key the main config gains shows up here,
    so that the BlueOS config is reviewed with it (values may differ)."""
    data = yaml.safe_load((BLUEOS_DIR / "service.yaml").read_text())
    base = yaml.safe_load((ROOT / "config" / "service.yaml").read_text())
    assert set(data) == set(base)
    for name, section in base.items():
        if isinstance(section, dict):
            assert set(data[name]) == set(section), name

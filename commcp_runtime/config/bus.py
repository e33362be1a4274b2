"""How a process joins the Zenoh network: the ``[bus]`` section of a run's configuration,
which is also what :meth:`commcp_runtime.bus.Bus.open` takes (one type, no conversion).

Its config keys (``bus.mode``, ``bus.listen``, ``bus.connect``, ``bus.connect_timeout_s``,
``bus.zenoh_config``) are checked like every other section's; ``multicast`` and ``shared_memory`` are options of
the session alone, set by the code that opens it (no config key sets them, so a run's
configuration, its overrides and its records never carry them).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, get_args

from commcp_runtime.certcheck import check_tls
from commcp_runtime.config.sections import SESSION_ONLY, need
from commcp_runtime.errors import CommCPError

if TYPE_CHECKING:
    import zenoh

# Zenoh retries a connect endpoint it could not reach, or whose link broke, after 250 ms,
# doubling up to 1 s: a restarted router or hub is found again within about a second.
CONNECT_RETRY = "{period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 2}"
UNIXSOCK = "unixsock-stream/"
UNIX_PATH_MAX = 107  # bytes of a unix socket path (sun_path holds 108 with the final NUL)
# What a process listens on unless asked otherwise (``commcp up`` gives each of its children
# a unix socket in the run's private directory instead; ``commcp calibrate`` listens on none).
DEFAULT_LISTEN = ("tcp/127.0.0.1:0",)
BusMode = Literal["peer", "client", "router"]  # Zenoh's session modes


@dataclass(frozen=True)
class BusConfig:
    """How a process joins the Zenoh network.

    Default: peer mode, listening on a free loopback port, multicast scouting off; peers
    find each other through the endpoints in ``connect`` (and Zenoh's gossip). ``listen=()``
    listens on nothing: such a peer reaches the others only through links it opens itself
    (its ``connect`` endpoints, and the listening peers gossip tells it of); two peers that
    both listen on nothing never reach each other, Zenoh's peers do not route between peers.

    ``connect_timeout_s``: a peer or client with ``connect`` endpoints waits in
    :meth:`Bus.open` until it reaches every one of them, and fails after this long with a
    BusError naming them; 0 waits without limit (a peer then opens at once and goes on
    trying in the background, a client waits for its router). A router never waits: routers
    may start in any order. Once connected, a broken link is retried every second at most.

    ``shared_memory=False`` turns Zenoh's shared-memory transport off for this session, so
    same-host peers send it their payloads over the socket. Long-lived processes that
    receive large payloads from short-lived peers (inference workers) need this: Zenoh
    1.10 keeps every sender's shared-memory segment mapped in the receiver for the
    receiver's lifetime, about 17 MB and 2 descriptors per sending process.

    ``zenoh_config``: a Zenoh JSON5 configuration file (``--zenoh-config FILE``) the
    session starts from: TLS, authentication, access control, transport tuning. The settings
    above are then written over it (mode, listen and connect endpoints, connect timeout and
    retry, multicast scouting, shared memory); every other key of the file is kept.
    """

    mode: BusMode = "peer"
    listen: tuple[str, ...] = DEFAULT_LISTEN
    connect: tuple[str, ...] = ()
    multicast: bool = field(default=False, metadata=SESSION_ONLY)
    connect_timeout_s: float = 10.0
    shared_memory: bool = field(default=True, metadata=SESSION_ONLY)
    zenoh_config: str = ""

    def __post_init__(self) -> None:
        need(self.mode in get_args(BusMode), "bus.mode", f"peer, client or router, got {self.mode!r}")
        need(
            math.isfinite(self.connect_timeout_s) and self.connect_timeout_s >= 0,
            "bus.connect_timeout_s",
            f">= 0 s (0: no limit), got {self.connect_timeout_s}",
        )
        for endpoint in (*self.listen, *self.connect):
            check_endpoint(endpoint)
        if self.mode == "client" and not self.connect:
            raise CommCPError("client mode needs at least one --connect endpoint")
        if self.zenoh_config and not os.path.isfile(self.zenoh_config):
            why = "is a directory" if os.path.isdir(self.zenoh_config) else "no such file"
            raise CommCPError(f"{self.zenoh_config}: {why} (bus.zenoh_config)")

    @property
    def waits_for_connect(self) -> bool:
        """Whether :meth:`Bus.open` fails when a connect endpoint stays unreachable."""
        return bool(self.connect) and self.mode != "router" and self.connect_timeout_s > 0

    def to_zenoh(self) -> zenoh.Config:
        """The Zenoh configuration of this session."""
        import zenoh  # here, not at the top: reading a run's configuration needs no Zenoh

        conf = load_zenoh_config(self.zenoh_config) if self.zenoh_config else zenoh.Config()
        conf.insert_json5("mode", f'"{self.mode}"')
        if self.mode != "client":
            conf.insert_json5("listen/endpoints", _json_list(self.listen))
        conf.insert_json5("connect/endpoints", _json_list(self.connect))
        if self.waits_for_connect:
            conf.insert_json5("connect/timeout_ms", str(max(1, round(self.connect_timeout_s * 1000))))
            conf.insert_json5("connect/exit_on_failure", "true")
        else:  # keep trying in the background (peer, router) or wait for the router (client)
            conf.insert_json5("connect/timeout_ms", "-1")
            conf.insert_json5("connect/exit_on_failure", "false")
        conf.insert_json5("connect/retry", CONNECT_RETRY)
        conf.insert_json5("scouting/multicast/enabled", "true" if self.multicast else "false")
        if not self.shared_memory:
            conf.insert_json5("transport/shared_memory/enabled", "false")
        return conf


# Files a Zenoh configuration names; a relative one is taken relative to the configuration
# file's directory (Zenoh itself would take it relative to the working directory), so a
# certificate directory can be copied anywhere.
CONFIG_FILE_KEYS = (
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/connect_private_key",
    "transport/link/tls/connect_certificate",
    "transport/auth/usrpwd/dictionary_file",
)


def load_zenoh_config(path: str) -> zenoh.Config:
    """A Zenoh JSON5 configuration file; CommCPError ``<path>: <problem>`` when it is not one."""
    import json

    import zenoh

    try:
        conf = zenoh.Config.from_file(path)
    except Exception as exc:  # zenoh raises its own ZError, naming the JSON5 problem
        text = " ".join(str(exc).split()).split(" at /", 1)[0]
        raise CommCPError(f"{path}: not a Zenoh configuration: {text}") from None
    base = os.path.dirname(os.path.abspath(path))
    for key in CONFIG_FILE_KEYS:
        try:
            value = json.loads(conf.get_json(key))
        except Exception:
            continue
        if isinstance(value, str) and value and not os.path.isabs(value):
            conf.insert_json5(key, json.dumps(os.path.join(base, value)))
    try:
        tls = json.loads(conf.get_json("transport/link/tls"))
    except Exception:
        tls = None
    if isinstance(tls, dict):
        try:
            check_tls(tls)  # an expired or foreign certificate: one line now, not a silent refusal later
        except CommCPError as exc:
            raise CommCPError(f"{exc} (in {path})") from None
    return conf


def file_endpoints(path: str, kind: str) -> tuple[str, ...]:
    """The ``listen`` or ``connect`` endpoints a Zenoh configuration file names (none: ())."""
    import json

    conf = load_zenoh_config(path)
    try:
        value = json.loads(conf.get_json(f"{kind}/endpoints"))
    except Exception:
        return ()
    if isinstance(value, dict):  # per-mode endpoints: {router: [...], peer: [...], client: [...]}
        value = value.get("router", [])
    return tuple(str(v) for v in value) if isinstance(value, list) else ()


def check_endpoint(endpoint: str) -> None:
    """CommCPError unless ``endpoint`` looks like ``<protocol>/<address>`` (a unix socket
    path of at most :data:`UNIX_PATH_MAX` bytes)."""
    if "/" not in endpoint:
        raise CommCPError(f"endpoint {endpoint!r} must look like tcp/127.0.0.1:7447")
    path = unix_socket_path(endpoint)
    if path is not None and not 0 < len(os.fsencode(path)) <= UNIX_PATH_MAX:
        raise CommCPError(
            f"endpoint {endpoint!r}: a unix socket path must have 1 to "
            f"{UNIX_PATH_MAX} bytes, this one has {len(os.fsencode(path))}"
        )


def unix_socket_path(endpoint: str) -> str | None:
    """The file of a ``unixsock-stream/<path>`` endpoint (None for other protocols)."""
    if not endpoint.startswith(UNIXSOCK):
        return None
    return endpoint[len(UNIXSOCK) :].split("#", 1)[0].split("?", 1)[0]


def _json_list(values: tuple[str, ...]) -> str:
    return "[" + ",".join(f'"{v}"' for v in values) + "]"

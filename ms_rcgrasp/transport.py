"""Opening Zenoh sessions from one small config, for every process of the project.

Peer mode on loopback is the embedded default: the teleop client listens on
`tcp/127.0.0.1:7447` and everything else connects to it, so nothing (no router, no multicast)
has to be set up, and every local process is trusted. Across machines a run uses Zenoh's own TLS
with client certificates from the lab's CA (`certs.py`, `--tls DIR`): endpoints become `tls/`,
a peer without a certificate of that CA forms no session, and every peer loads the access-control
rules that let each role (learner, worker, teleop, operator) put, subscribe, query and answer on
its own keys only (in peer mode each peer enforces them on its own side). Listening beyond
loopback without TLS is refused unless asked for (`--insecure`). docs/security.md has the model.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import zenoh

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


@dataclass
class TLSConfig:
    """Which of the lab's certificates a process opens its session with."""

    folder: str
    """the lab's certificate folder (`rcgrasp certs init` / `issue`)"""
    role: str
    """the process's role: learner, worker, teleop or operator (set by the command, not the user)"""
    name: str | None = None
    """which `<role>.<name>.pem` (None: the only one of the role in the folder)"""


@dataclass
class ZenohConfig:
    mode: str = "peer"
    """'peer' (default) or 'client' (through a zenohd router)"""
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=list)
    multicast_scouting: bool = False
    """off by default: explicit endpoints work in sandboxes and containers where multicast does not"""
    tls: TLSConfig | None = None
    """mutual TLS and the roles' access control (None: plain TCP, for loopback)"""
    insecure: bool = False
    """allow listening on a non-loopback address without TLS (anyone who reaches it joins the run)"""

    def endpoints(self) -> tuple[list[str], list[str]]:
        """(listen, connect) as the session opens them: `tls/` ones with TLS (a `tcp/` endpoint
        given with `--tls` is made `tls/`)."""
        if self.tls is None:
            return list(self.listen), list(self.connect)
        return [_as_tls(e) for e in self.listen], [_as_tls(e) for e in self.connect]

    def to_zenoh(self) -> zenoh.Config:
        if self.mode not in ("peer", "client"):
            raise ValueError(f"zenoh mode must be 'peer' or 'client', got {self.mode!r}")
        listen, connect = self.endpoints()
        if self.tls is None:
            exposed = [e for e in listen if not _loopback(e)]
            if exposed and not self.insecure:
                raise ValueError(f"refusing to listen on {exposed} without TLS: any process that reaches it could "
                                 "drive the run; give --tls DIR (see docs/security.md) or --insecure to do it anyway")
        config = zenoh.Config()
        config.insert_json5("mode", json.dumps(self.mode))
        config.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        if connect:
            config.insert_json5("connect/endpoints", json.dumps(connect))
        if listen or self.tls is not None:  # a TLS peer that only connects must not listen on the default tcp/
            config.insert_json5("listen/endpoints", json.dumps(listen))
        if self.tls is not None:
            for key, value in tls_settings(self.tls).items():
                config.insert_json5(key, json.dumps(value))
        return config


@dataclass
class RunSecurity:
    """How a run's learner and the workers it starts join Zenoh: plain loopback (the default), or
    TLS with the lab's certificates (`tls`: the folder; each process opens its session as its
    role's certificate). One object travels from the command line to every session it opens."""

    tls: str | None = None
    learner_name: str | None = None
    """which learner certificate (None: the only one in the folder)"""
    worker_name: str | None = None
    """which worker certificate the locally started workers use (None: the only one)"""
    insecure: bool = False

    def learner(self, listen: list[str]) -> ZenohConfig:
        tls = TLSConfig(self.tls, "learner", self.learner_name) if self.tls else None
        return ZenohConfig(listen=listen, tls=tls, insecure=self.insecure)

    def worker(self, connect: list[str]) -> ZenohConfig:
        tls = TLSConfig(self.tls, "worker", self.worker_name) if self.tls else None
        return ZenohConfig(connect=connect, tls=tls, insecure=self.insecure)


def tls_settings(tls: TLSConfig) -> dict:
    """The Zenoh config entries of a TLS peer: its certificate for both directions (in peer mode
    each side listens and connects), the lab CA, mutual authentication, and the access control."""
    from . import certs
    from .access_control import access_control

    me = certs.identity(tls.folder, tls.role, tls.name)
    link = {"root_ca_certificate": str(me.ca), "enable_mtls": True,
            "listen_private_key": str(me.key), "listen_certificate": str(me.cert),
            "connect_private_key": str(me.key), "connect_certificate": str(me.cert)}
    return {"transport/link/protocols": ["tls"], "transport/link/tls": link,
            "access_control": access_control(certs.issued(tls.folder))}


def is_loopback_host(host: str) -> bool:
    """Whether binding to `host` keeps a service on this machine (Zenoh, the operator page, Foxglove)."""
    host = host.strip("[]")
    return host in ("localhost", "127.0.0.1", "::1") or host.startswith("127.")


def _loopback(endpoint: str) -> bool:
    return is_loopback_host(endpoint.split("/", 1)[-1].rsplit(":", 1)[0])


def _as_tls(endpoint: str) -> str:
    protocol, _, address = endpoint.partition("/")
    if protocol not in ("tcp", "tls"):
        raise ValueError(f"with TLS, endpoints are tls/HOST:PORT (tcp/ ones are made tls/), got {endpoint!r}")
    return f"tls/{address}"


def open_session(config: ZenohConfig) -> zenoh.Session:
    try:
        return zenoh.open(config.to_zenoh())
    except zenoh.ZError as exc:
        raise RuntimeError(f"could not open a Zenoh session ({config}): {exc}") from exc


def free_loopback_endpoint() -> str:
    """A loopback endpoint on a free port: local jobs never collide with a running client or learner."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def add_security_arguments(parser, local_workers: bool = False) -> None:
    """`--tls DIR`, `--tls-name NAME`, `--insecure` (and `--tls-worker NAME` for commands that start
    workers): the same meaning for every command that opens a session."""
    parser.add_argument("--tls", metavar="DIR", help="join with TLS and access control, as this process's role's "
                                                     "certificate from the lab folder DIR (rcgrasp certs)")
    parser.add_argument("--tls-name", metavar="NAME", help="which certificate of the role (default: the only one)")
    if local_workers:
        parser.add_argument("--tls-worker", metavar="NAME",
                            help="the worker certificate the local workers use (default: the only one)")
    parser.add_argument("--insecure", action="store_true",
                        help="allow listening beyond loopback without TLS (anyone reaching the port joins)")


def security_from_arguments(args) -> RunSecurity:
    return RunSecurity(tls=args.tls, learner_name=args.tls_name, worker_name=getattr(args, "tls_worker", None),
                       insecure=args.insecure)


def tls_from_arguments(args, role: str) -> TLSConfig | None:
    """The TLS identity of a single-role command (a worker, the teleop client, an operator)."""
    return TLSConfig(args.tls, role, args.tls_name) if args.tls else None

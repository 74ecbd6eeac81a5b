"""The browser operator: a WebXR page (Quest browser, desktop fallback) bridged into Zenoh.

A headset's browser cannot speak Zenoh, so this one process serves the page and a WebSocket on the
same origin and stands in for the device on Zenoh: every message the page sends is checked with
the protocol's own rules (`decode_target`) and republished as a protocol-v1 `target` through the
project's Zenoh session (so it has the transport's TLS and access control where those are set up,
as the `operator` role), and every `state` the client publishes goes to the page, with the arm's
joint origins added (forward kinematics from the URDF) for the page's stick figure; the page builds
the robot itself from the URDF the bridge serves, and the cup from its mesh.

Access: HTTPS with a self-signed certificate made on first start (WebXR needs a secure context on a
LAN; plain HTTP is allowed on loopback only, e.g. through `adb reverse`), and a token made at
each start (a reconnecting page reuses it), printed inside the page's URL, without which the
WebSocket is refused (HTTP 403). One page
operates a session at a time; a second is told that the session is taken and closed.
"""

from __future__ import annotations

import asyncio
import json
import logging
import secrets
import ssl
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

from aiohttp import WSMsgType, web

from .. import certs
from ..kinematics import UrdfChain
from ..logs import RateLimitedLog
from ..objects.catalog import is_catalog_name, resolve_cups
from ..objects.cup import load_cup_spec
from ..paths import ARM_URDF
from ..transport import DEFAULT_ENDPOINT, ZenohConfig, is_loopback_host, open_session
from .protocol import ProtocolError, decode_state, decode_target, encode, state_key, target_key

log = logging.getLogger("rcgrasp.operator_web")

PAGE_DIR = Path(__file__).resolve().parent / "web"
VENDOR_HINT = "run scripts/bootstrap.sh (it installs the page's pinned three.js from the npm registry)"
BUSY_CLOSE_CODE = 4409
"""WebSocket close code a second page gets while another one operates the session"""


@dataclass
class WebOperatorConfig:
    session: str = "default"
    host: str = "127.0.0.1"
    """where the page is served; 0.0.0.0 (or the machine's LAN address) for a headset on the network"""
    port: int = 8443
    zenoh: ZenohConfig = field(default_factory=lambda: ZenohConfig(connect=[DEFAULT_ENDPOINT]))
    cert_dir: str = "~/.config/ms_rcgrasp/operator-web"
    """where the self-signed HTTPS certificate is kept between starts (the headset accepts it once)"""
    cert_hosts: tuple[str, ...] = ()
    """names and addresses the headset uses to reach this machine (loopback is always included)"""
    plain_http: bool = False
    """serve http:// (loopback only: browsers treat http://localhost as secure)"""
    cup_folders: tuple[str, ...] = ()
    """folders of imported cups (`rcgrasp object import`) the client may grasp: the page gets their
    meshes by the cup's name like the catalog's (`default` and the mug family are always served)"""
    token: str | None = None
    """the page's access token (None: a fresh one per start)"""
    max_message_bytes: int = 64 * 1024
    """a larger WebSocket frame closes the page's socket (code 1009), as the protocol's 64 KiB limit"""


class WebBridge:
    """Page <-> Zenoh. `app()` is the aiohttp application; `serve()` runs it until cancelled."""

    def __init__(self, config: WebOperatorConfig, session=None):
        if not (PAGE_DIR / "vendor" / "three.module.js").is_file():
            raise FileNotFoundError(f"{PAGE_DIR / 'vendor'} lacks three.js: {VENDOR_HINT}")
        self.config = config
        self.token = config.token or secrets.token_urlsafe(16)
        self.counts: Counter[str] = Counter()
        self.rejections = RateLimitedLog(log)
        self.chain = UrdfChain(ARM_URDF, "tcp")
        self._loop: asyncio.AbstractEventLoop | None = None
        self._operator: web.WebSocketResponse | None = None
        self._latest_state: str | None = None
        self._state_event: asyncio.Event | None = None
        self._own_session = session is None
        self.zenoh = open_session(config.zenoh) if session is None else session
        self._publisher = self.zenoh.declare_publisher(target_key(config.session))
        self._subscriber = self.zenoh.declare_subscriber(state_key(config.session), self._on_state_sample)

    # ------------------------------------------------------------------ Zenoh -> page
    def _on_state_sample(self, sample) -> None:
        """Zenoh's thread: validate, add the joint origins, hand the newest state to the loop."""
        try:
            state = decode_state(sample.payload.to_bytes())
        except ProtocolError as exc:
            self.rejections.warning("state", "ignored a malformed state: %s", exc)
            return
        data = asdict(state)  # the fields the protocol knows, parsed once
        data["link_points"] = self.link_points(state.joint_positions[:len(self.chain.active_joints)])
        text = json.dumps({"type": "state", "state": data})
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._publish_state, text)

    def _publish_state(self, text: str) -> None:
        self._latest_state = text
        if self._state_event is not None:
            self._state_event.set()

    def link_points(self, q) -> list[list[float]]:
        """Base-frame origins of every joint from the base to the TCP: the page's stick robot."""
        return [[0.0, 0.0, 0.0]] + [[round(float(v), 5) for v in f[:3, 3]] for f in self.chain.frames(q)]

    # ------------------------------------------------------------------ page -> Zenoh
    def handle_browser_message(self, text: str) -> str | None:
        """Publish one page message as a protocol-v1 target; returns why it was refused, or None."""
        try:
            message = decode_target(text.encode())
        except ProtocolError as exc:
            return self._reject(str(exc).split(":")[0], str(exc))
        self._publisher.put(encode(message))  # re-encoded: normalised, and only the fields the protocol knows
        self.counts["published"] += 1
        return None

    def _reject(self, reason: str, detail: str) -> str:
        self.counts["rejected"] += 1
        self.rejections.warning(reason, "refused a page message: %s", detail)
        return detail

    # ------------------------------------------------------------------ HTTP
    def app(self) -> web.Application:
        app = web.Application(client_max_size=self.config.max_message_bytes)
        app.router.add_get("/", self._index)
        app.router.add_get("/ws", self._websocket)
        app.router.add_static("/static", PAGE_DIR, follow_symlinks=False)
        app.router.add_get("/robot.urdf", self._robot)
        app.router.add_get("/cup/{name}/cup_visual.obj", self._cup_mesh)
        app.on_startup.append(self._started)
        return app

    async def _started(self, app: web.Application) -> None:
        self._loop = asyncio.get_running_loop()
        self._state_event = asyncio.Event()

    async def _index(self, request: web.Request) -> web.FileResponse:
        return web.FileResponse(PAGE_DIR / "index.html", headers={"Cache-Control": "no-store"})

    async def _robot(self, request: web.Request) -> web.FileResponse:
        """The arm's URDF, which the page builds the robot from (urdf-loader)."""
        return web.FileResponse(ARM_URDF, headers={"Content-Type": "application/xml"})

    async def _cup_mesh(self, request: web.Request) -> web.StreamResponse:
        """The visual mesh of the cup a state names; a name that is neither the catalog's nor an
        imported folder's given at start is a 404 (the page then draws a plain cup)."""
        folder = await asyncio.get_running_loop().run_in_executor(None, self._cup_folder, request.match_info["name"])
        if folder is None:
            raise web.HTTPNotFound(text="no such cup")
        return web.FileResponse(folder / "cup_visual.obj", headers={"Content-Type": "text/plain"})

    def _cup_folder(self, name: str) -> Path | None:
        """The folder of the cup called `name`: the catalog's (a family mug is generated on first
        use, as every env does) or one of `cup_folders`; never a path taken from the request."""
        for folder in self.config.cup_folders:
            if load_cup_spec(folder).name == name:
                return Path(folder)
        return resolve_cups(name)[0] if is_catalog_name(name) else None

    async def _websocket(self, request: web.Request) -> web.StreamResponse:
        if not secrets.compare_digest(request.query.get("token", ""), self.token):
            self.counts["bad token"] += 1
            log.warning("refused a page from %s: wrong or missing token", request.remote)
            raise web.HTTPForbidden(text="wrong or missing token: open the URL rcgrasp operator-web printed")
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=self.config.max_message_bytes)
        await ws.prepare(request)
        if self._operator is not None and not self._operator.closed:
            self.counts["busy"] += 1
            await ws.send_json({"type": "busy", "session": self.config.session,
                                "reason": "another page operates this session"})
            await ws.close(code=BUSY_CLOSE_CODE, message=b"session taken")
            return ws
        self._operator = ws
        log.info("a page from %s operates session %r", request.remote, self.config.session)
        await ws.send_json({"type": "hello", "session": self.config.session, "protocol": 1})
        forward = asyncio.create_task(self._forward_states(ws))
        try:
            await self._receive(ws)
        finally:
            forward.cancel()
            self._operator = None
            log.info("the page from %s left", request.remote)
        return ws

    async def _receive(self, ws: web.WebSocketResponse) -> None:
        last_reply: dict[str, float] = {}
        async for msg in ws:  # a frame over max_message_bytes closes the socket (1009) inside aiohttp
            if msg.type == WSMsgType.ERROR:
                self._reject("socket error", f"{ws.exception()}")
                break
            if msg.type != WSMsgType.TEXT:
                reason = self._reject("not text", f"a {msg.type.name} frame (the protocol is JSON text)")
            else:
                reason = self.handle_browser_message(msg.data)
            if reason is not None and time.monotonic() - last_reply.get(reason, -1e9) > 1.0:
                last_reply[reason] = time.monotonic()  # the page hears each reason at most once a second
                await ws.send_json({"type": "rejected", "reason": reason})

    async def _forward_states(self, ws: web.WebSocketResponse) -> None:
        """The newest state only: a slow page skips states rather than falling behind."""
        assert self._state_event is not None
        while not ws.closed:
            await self._state_event.wait()
            self._state_event.clear()
            if self._latest_state is not None:
                await ws.send_str(self._latest_state)

    # ------------------------------------------------------------------ running
    def ssl_context(self) -> ssl.SSLContext | None:
        if self.config.plain_http:
            if not is_loopback_host(self.config.host):
                raise ValueError(f"plain HTTP on {self.config.host} would let anyone on the network watch the token; "
                                 "plain HTTP is for loopback only (adb reverse): drop --plain-http")
            return None
        cert, key = certs.self_signed(self.config.cert_dir, (*self.config.cert_hosts, self.config.host))
        context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
        context.load_cert_chain(cert, key)
        return context

    def url(self, host: str | None = None) -> str:
        scheme = "http" if self.config.plain_http else "https"
        host = host or ("127.0.0.1" if self.config.host in ("0.0.0.0", "::") else self.config.host)
        return f"{scheme}://{host}:{self.config.port}/?token={self.token}"

    async def serve(self, on_ready=None) -> None:
        runner = web.AppRunner(self.app(), access_log=None)
        await runner.setup()
        site = web.TCPSite(runner, self.config.host, self.config.port, ssl_context=self.ssl_context())
        await site.start()
        if on_ready:
            on_ready(self)
        try:
            await asyncio.Event().wait()
        finally:
            await runner.cleanup()

    def close(self) -> None:
        self._subscriber.undeclare()
        self._publisher.undeclare()
        if self._own_session:
            self.zenoh.close()


def run_operator_web(config: WebOperatorConfig) -> None:
    bridge = WebBridge(config)

    def ready(b: WebBridge) -> None:
        print(f"operator page for session {config.session!r}: {b.url()}", flush=True)
        print("  desktop: open it in a browser; headset: open it in the Quest browser (same network, with this "
              "machine's address, or `adb reverse tcp:%d tcp:%d` and the URL as is)" % (config.port, config.port),
              flush=True)

    try:
        asyncio.run(bridge.serve(ready))
    except KeyboardInterrupt:
        pass
    finally:
        bridge.close()

"""The `rcgrasp` subcommands that make what a run learns from: the teleop client, the operators
(scripted, the browser page), demo sets, and objects imported from meshes."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

CUP_HELP = ("the cup: default, train / test (the mug family's splits: each episode's shape drawn from its seed), "
            "a family mug's name, or a cup folder")


def _zenoh_args(p: argparse.ArgumentParser, default_role: str, listen: bool = True) -> None:
    """`listen=False`: the command only connects (its own --listen means something else)."""
    from ms_rcgrasp.transport import add_security_arguments

    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to, e.g. tcp/HOST:7447 (repeatable)")
    if listen:
        p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                       help="Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)")
    p.add_argument("--mode", choices=["peer", "client"], default="peer", help="Zenoh mode (client: via a router)")
    add_security_arguments(p)
    p.set_defaults(zenoh_role=default_role)


def _zenoh_config(args: argparse.Namespace, role: str):
    from ms_rcgrasp.transport import DEFAULT_ENDPOINT, ZenohConfig, tls_from_arguments

    connect, listen = args.connect or [], args.listen or []
    if not connect and not listen:
        (listen if args.zenoh_role == "listen" else connect).append(DEFAULT_ENDPOINT)
    return ZenohConfig(mode=args.mode, connect=connect, listen=listen, tls=tls_from_arguments(args, role),
                       insecure=args.insecure)


def _teleop(args: argparse.Namespace) -> int:
    from pathlib import Path

    from ms_rcgrasp.teleop.client import TeleopClient
    from ms_rcgrasp.teleop.config import TeleopConfig

    config = TeleopConfig(session=args.session, out=Path(args.out), seed=args.seed, cup=args.cup, lockstep=args.lockstep,
                          max_episodes=args.episodes, zenoh=_zenoh_config(args, "teleop"), operator_id=args.operator_id,
                          foxglove_port=args.foxglove)
    try:
        finished = TeleopClient(config).run()
    except ValueError as exc:  # a refused endpoint, a missing certificate
        raise SystemExit(f"rcgrasp teleop: {exc}") from None
    print(f"{len(finished)} episodes recorded, {sum(f['success'] for f in finished)} successful, in {args.out}")
    return 0


def _add_teleop(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("teleop", help="headless teleop client: follows operator targets from Zenoh, records MCAP demos")
    p.add_argument("--session", default="default", help="session name in the Zenoh keys rcgrasp/teleop/<session>/...")
    p.add_argument("--out", default="demos", help="folder for episode_*.mcap recordings")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode (then +1 per episode)")
    p.add_argument("--cup", default="default", help=CUP_HELP)
    p.add_argument("--episodes", type=int, default=None, help="stop after this many episodes (default: serve forever)")
    p.add_argument("--lockstep", action="store_true",
                   help="wait for the operator's answer to every state instead of running in real time")
    p.add_argument("--operator-id", default="unknown", help="who operates, stored in each episode's metadata")
    p.add_argument("--foxglove", type=int, nargs="?", const=8765, default=None, metavar="PORT",
                   help="watch the session live in Foxglove: the recording's topics on ws://127.0.0.1:PORT "
                        "(default 8765; loopback only, reach it by SSH tunnel)")
    _zenoh_args(p, "listen")
    p.set_defaults(func=_teleop)


def _operator(args: argparse.Namespace) -> int:
    from ms_rcgrasp.teleop.operator import OperatorConfig, run_operator

    try:
        ended = run_operator(OperatorConfig(session=args.session, episodes=args.episodes, seed=args.seed,
                                            zenoh=_zenoh_config(args, "operator")))
    except ValueError as exc:
        raise SystemExit(f"rcgrasp operator: {exc}") from None
    print(f"operator done: {ended} episodes")
    return 0


def _add_operator(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("operator", help="scripted human-like operator: sees the state topic, publishes targets")
    p.add_argument("--session", default="default")
    p.add_argument("--episodes", type=int, default=1)
    p.add_argument("--seed", type=int, default=0, help="seed of the operator's noise")
    _zenoh_args(p, "connect")
    p.set_defaults(func=_operator)


def _operator_web(args: argparse.Namespace) -> int:
    from ms_rcgrasp.teleop.web_bridge import WebOperatorConfig, run_operator_web

    host, _, port = args.page.rpartition(":")
    if not port.isdigit():
        raise SystemExit(f"rcgrasp operator-web: --listen wants HOST:PORT, got {args.page!r}")
    args.listen = None  # the page's address, not a Zenoh endpoint: the bridge connects to the client
    config = WebOperatorConfig(session=args.session, host=host or "127.0.0.1", port=int(port),
                               zenoh=_zenoh_config(args, "operator"), cert_dir=args.cert_dir,
                               cert_hosts=tuple(args.cert_host), plain_http=args.plain_http,
                               cup_folders=tuple(args.cup_folder))
    try:
        run_operator_web(config)
    except (ValueError, FileNotFoundError, OSError) as exc:
        raise SystemExit(f"rcgrasp operator-web: {exc}") from None
    return 0


def _add_operator_web(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("operator-web", help="the operator page (WebXR headset or desktop browser) bridged into Zenoh")
    p.add_argument("--session", default="default")
    p.add_argument("--listen", dest="page", default="127.0.0.1:8443", metavar="HOST:PORT",
                   help="where the page is served (0.0.0.0:8443 for a headset on the network)")
    p.add_argument("--cert-host", action="append", default=[], metavar="NAME",
                   help="a name or address the headset reaches this machine by, for the page's certificate")
    p.add_argument("--cert-dir", default="~/.config/ms_rcgrasp/operator-web",
                   help="where the page's self-signed certificate is kept")
    p.add_argument("--plain-http", action="store_true", help="http:// instead of https:// (loopback only)")
    p.add_argument("--cup-folder", action="append", default=[], metavar="DIR",
                   help="an imported cup's folder the client grasps (its --cup DIR), so the page draws its mesh")
    _zenoh_args(p, "connect", listen=False)
    p.set_defaults(func=_operator_web)


def _demos(args: argparse.Namespace) -> int:
    import json

    from ms_rcgrasp.demos import dataset, export
    from ms_rcgrasp.teleop.record import record_demos

    if args.action == "record":
        args.dir = args.out or args.dir  # --out is DIR's other spelling when recording
        summary = record_demos(args.dir, episodes=args.episodes, seed=args.seed, endpoint=args.endpoint,
                                     tls=args.tls, parallel=args.parallel, cup=args.cup)
        print(dataset.format_summary(summary))
        return 0 if summary["successful"] > 0 else 1
    if args.action == "info":
        summary = dataset.DemoSet(args.dir).summary()
        print(json.dumps(summary, indent=2) if args.json else dataset.format_summary(summary))
        return 0
    path = export.export_maniskill(args.dir, args.out or str(Path(args.dir) / "maniskill"))
    print(f"wrote {path} and its .json")
    return 0


def _add_demos(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demos", help="demonstration sets: record (client + scripted operator), info, export")
    p.add_argument("action", choices=["record", "info", "export"])
    p.add_argument("dir", nargs="?", default="demos", help="the set's folder (default: demos)")
    p.add_argument("--episodes", type=int, default=50, help="record: episodes (the paper's set has 50)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--endpoint", default="tcp/127.0.0.1:7447", help="record: the client's Zenoh listen endpoint")
    p.add_argument("--tls", metavar="DIR", help="record: the client and the scripted operator join with TLS as the "
                                                "teleop and operator certificates of the lab folder DIR")
    p.add_argument("--cup", default="default", help="record: " + CUP_HELP)
    p.add_argument("--parallel", type=int, default=1,
                   help="record: client-operator pairs recording consecutive seed ranges at once (one core each)")
    p.add_argument("--format", choices=["maniskill"], default="maniskill", help="export: the target format")
    p.add_argument("--out", default=None,
                   help="record: the set's folder (same as DIR); export: output folder (default: DIR/maniskill)")
    p.add_argument("--json", action="store_true", help="info: print JSON")
    p.set_defaults(func=_demos)


def _object(args: argparse.Namespace) -> int:
    from ms_rcgrasp.objects.importer import ImportRequest, import_object

    request = ImportRequest(Path(args.mesh), tuple(args.grasp_point), tuple(args.grasp_direction), Path(args.out),
                            closing_axis=tuple(args.closing_axis) if args.closing_axis else None, scale=args.scale,
                            mass=args.mass, density=args.density, coacd_threshold=args.coacd_threshold, name=args.name)
    try:
        data = import_object(request)
    except ValueError as exc:
        raise SystemExit(f"rcgrasp object import: {exc}") from None
    print(f"wrote {args.out}: {data['collision']['parts']} convex hulls (CoACD), {1000 * data['mass']:.0f} g, "
          f"grasp width {1000 * data['grasp']['grasp_width']:.1f} mm; use it as cup={args.out}")
    return 0


def _add_object(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("object", help="import your own object from a mesh as a cup folder (cup=DIR in every env)")
    p.add_argument("action", choices=["import"])
    p.add_argument("mesh", help="a watertight mesh: .obj, .stl, .glb, .gltf or .ply")
    p.add_argument("--grasp-point", type=float, nargs=3, required=True, metavar=("X", "Y", "Z"),
                   help="the point between the finger pads at the grasp, in the mesh's frame and units")
    p.add_argument("--grasp-direction", type=float, nargs=3, required=True, metavar=("DX", "DY", "DZ"),
                   help="the direction the hand approaches along (its z axis at the grasp)")
    p.add_argument("--closing-axis", type=float, nargs=3, metavar=("CX", "CY", "CZ"),
                   help="the fingers' travel, perpendicular to the approach (default: horizontal)")
    p.add_argument("--scale", type=float, default=1.0, help="mesh units to metres (0.001 for millimetres)")
    mass = p.add_mutually_exclusive_group()
    mass.add_argument("--mass", type=float, help="kg (default: from --density)")
    mass.add_argument("--density", type=float, help="kg/m^3 (default 1000)")
    p.add_argument("--coacd-threshold", type=float, default=0.05, help="CoACD's concavity threshold (default 0.05)")
    p.add_argument("--name", help="the object's name (default: the folder's)")
    p.add_argument("--out", required=True, help="the cup folder to write")
    p.set_defaults(func=_object)


DATA_SUBCOMMANDS: tuple[Callable[[argparse._SubParsersAction], None], ...] = (
    _add_teleop, _add_operator, _add_operator_web, _add_demos, _add_object)
"""in --help's order"""

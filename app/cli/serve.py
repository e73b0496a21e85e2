"""`aogplan serve [--host H] [--port P] [--demo | --domain DIR]`: run the service (one uvicorn
worker).

`--demo` seeds the demo data (the household domain and the benchmark splits, images
included) on first start, enqueues the pipeline when no model exists yet (so POST /plan
answers within minutes; the dashboard shows its progress), and lets POST /plan answer without
an API key. `--domain DIR`
installs that domain folder first (into an empty database on first start; later starts install
it again, which changes nothing unless the files changed: see `aogplan domain install`).
Without either, an empty database gets the bundled household domain. Every other setting comes
from the `AOGPLAN_*` environment (app/config.py).
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

from app.cli.domain import install_into
from app.config import Settings
from app.db import get_database, upgrade
from app.security.bootstrap import login_notice
from app.seed import seed_demo


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "serve",
        help="run the service (HTTP API, pages, in-process worker)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    parser.add_argument("--port", type=_port, default=8000, help="TCP port (default 8000)")
    parser.add_argument(
        "--demo",
        action="store_true",
        help="seed the demo data and start the pipeline on first start; /plan needs no API key",
    )
    parser.add_argument(
        "--domain",
        type=Path,
        metavar="DIR",
        help="install this domain folder (vocabulary.json + *.aog) before serving",
    )
    parser.add_argument(
        "--log-level",
        default="info",
        choices=["critical", "error", "warning", "info", "debug"],
        help="uvicorn's log level (default info)",
    )
    parser.set_defaults(func=run)


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 < port < 65536:
        raise argparse.ArgumentTypeError(f"port {port} is outside 1..65535")
    return port


def run(args: argparse.Namespace) -> int:
    # Deferred: the web stack (uvicorn, FastAPI, every route) loads only to serve.
    import uvicorn

    from app.main import create_app

    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    settings = demo_settings(demo=args.demo)
    if args.demo and args.domain:
        raise ValueError(
            "--demo seeds the household domain; --domain DIR installs another: pick one"
        )
    if args.demo:
        _seed_demo(settings)
    if args.domain:
        _install_domain(settings, args.domain)

    print(login_notice(settings, f"http://{args.host}:{args.port}", demo=args.demo), flush=True)
    app = create_app(settings)
    print(f"aogplan: serving on http://{args.host}:{args.port} (API docs at /docs)", flush=True)
    # Forwarded headers are the app's business (the `trusted_proxies` setting), not uvicorn's
    # default of believing 127.0.0.1.
    uvicorn.run(
        app,
        host=args.host,
        port=args.port,
        log_level=args.log_level,
        workers=1,
        proxy_headers=False,
    )
    return 0


def demo_settings(*, demo: bool) -> Any:
    """The environment's settings; the demo's open /plan and first-start pipeline on top."""

    return Settings(plan_requires_key=False, auto_pipeline=True) if demo else Settings()


def _seed_demo(settings: Any) -> None:
    """Seed the demo data unless it is there already (app.seed does the work, idempotently)."""

    seed_demo(settings)


def _install_domain(settings: Any, folder: Path) -> None:

    database = get_database(settings)
    upgrade(database)
    report = install_into(database, folder)
    if report is None:
        raise ValueError(f"--domain {folder}: the folder does not validate (problems above)")
    print(report.summary(), flush=True)

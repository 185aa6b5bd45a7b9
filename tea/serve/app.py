"""``tea-serve``: the Hydra app of the policy server (conf/serve.yaml: the groups of ``run.py`` plus ``serve:``).

Start-up is ``run.py``'s (config checked, models loaded, run folder locked before the port opens; a mistake prints
one line and exits 2); Ctrl-C / SIGTERM drain the steps in flight, record the open episodes and exit 0.
"""

from __future__ import annotations

import asyncio
import logging
import os
import signal
import sys
from dataclasses import fields
from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from tea.core import secrets
from tea.core.errors import FatalError
from tea.core.jsonio import atomic_write_json
from tea.runtime.app import config_path
from tea.runtime.config import composed, run_hydra
from tea.serve.policy import SERVE_KEY, Policy
from tea.serve.server import PolicyServer, ServeSettings, read_token

log = logging.getLogger("tea.serve")
SERVE_JSON = "serve.json"


def serve(cfg: DictConfig, stop: asyncio.Event | None = None, on_ready=None) -> None:
    """Check, load, lock, then serve until ``stop`` is set (or a signal arrives)."""
    node = OmegaConf.to_container(cfg.get(SERVE_KEY) or {}, resolve=True)
    known = {f.name for f in fields(ServeSettings)}
    unknown = sorted(set(node) - known)
    if unknown:
        raise FatalError(f"config error: unknown key serve.{unknown[0]} (serve takes: {', '.join(sorted(known))})")
    settings = ServeSettings(**node)
    token = read_token(settings, dict(os.environ))
    policy = Policy(cfg, Path(str(cfg.out_dir)), labels=settings.labels, max_pixels=settings.max_frame_pixels)
    policy.preflight()
    policy.open()
    server = PolicyServer(policy, settings, token)

    async def main() -> None:
        ev = stop or asyncio.Event()
        loop = asyncio.get_running_loop()
        if stop is None:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, ev.set)

        def ready(port: int) -> None:
            atomic_write_json(policy.out / SERVE_JSON, {"host": settings.host, "port": port, "pid": os.getpid(),
                                                        "url": f"ws://{settings.host}:{port}/v1/policy",
                                                        "auth": token is not None})
            print(f"tea-serve: {policy.agent.name}{' (stand-in models)' if policy.stand_in else ''} on "
                  f"ws://{settings.host}:{port}/v1/policy{'' if token else ' (no token: loopback only)'}; "
                  f"sessions recorded in {policy.out}", flush=True)
            if on_ready is not None:
                on_ready(port)

        await server.serve(ev, ready)

    try:
        asyncio.run(main())
    finally:
        (policy.out / SERVE_JSON).unlink(missing_ok=True)  # no stale address once the server is gone
        summary = policy.close()
        if summary:
            print(f"tea-serve: stopped; {summary.get('count', 0)} labelled episode(s) scored: SR {summary.get('SR')}",
                  flush=True)
        else:
            print("tea-serve: stopped", flush=True)


def main(cfg: DictConfig) -> None:
    composed()
    secrets.install()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    logging.getLogger("websockets").setLevel(logging.WARNING)  # one line per connection and health check is noise
    try:
        serve(cfg)
    except FatalError as e:
        print(secrets.scrub(f"tea-serve: {e}"), file=sys.stderr)
        raise SystemExit(2) from None
    except OSError as e:  # the port is taken, the address is not ours
        print(secrets.scrub(f"tea-serve: cannot listen: {e}"), file=sys.stderr)
        raise SystemExit(2) from None


def cli() -> None:
    """Console script ``tea-serve``."""
    secrets.install()
    run_hydra(hydra.main(version_base="1.3", config_path=config_path(), config_name="serve")(main), config_path(),
              "serve")

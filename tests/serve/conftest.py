"""A tea-serve server on a free loopback port, in this process (its own thread and event loop)."""

from __future__ import annotations

import asyncio
import threading
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from tea.serve import app
from tests.conftest import CONF_DIR


def compose_serve_cfg(split, out: Path, *overrides):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="serve", overrides=[
            "dataset=a2a", f"dataset.root={split}", f"out_dir={out}", f"name={out.name}",
            f"cache.dir={out.parent / 'cache-serve'}", "progress=false", "serve.port=0", *overrides])


class Running:
    """A server started by ``serve(cfg, stop, on_ready)``; ``stop()`` drains it and waits for the thread."""

    def __init__(self, cfg):
        self.error: BaseException | None = None
        self.ready = threading.Event()
        self.stop_event: asyncio.Event | None = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.out = Path(str(cfg.out_dir))

        def on_ready(port: int) -> None:
            self.port, self.loop = port, asyncio.get_running_loop()
            self.ready.set()

        def target() -> None:
            try:
                self.stop_event = asyncio.Event()
                app.serve(cfg, self.stop_event, on_ready)
            except BaseException as e:  # reported by the test that waits for the server
                self.error = e
                self.ready.set()

        self.thread = threading.Thread(target=target, daemon=True)
        self.thread.start()
        assert self.ready.wait(120), "server did not start"
        if self.error is not None:
            raise self.error
        self.url = f"ws://127.0.0.1:{self.port}/v1/policy"

    def stop(self) -> None:
        if self.loop is not None and self.thread.is_alive():
            self.loop.call_soon_threadsafe(self.stop_event.set)
        self.thread.join(60)
        assert not self.thread.is_alive(), "server did not stop"


@pytest.fixture
def start_server():
    started: list[Running] = []

    def start(cfg):
        r = Running(cfg)
        started.append(r)
        return r

    yield start
    for r in started:
        r.stop()

"""A small synchronous client of ``tea-policy/1`` (importable without torch; docs/serving.md shows its use), and
``RemoteAgent``: an agent whose decisions come from a ``tea-serve`` server (``run.py agent=remote``).
"""

from __future__ import annotations

import itertools
import os
from typing import Any

from websockets.sync.client import connect

from tea.core.types import Decision, Frame, StepRecord, Subtask
from tea.method.agent import EpisodeState
from tea.serve import protocol as P


class PolicyError(RuntimeError):
    """The server answered a request with an ``error`` (``code``: one of ``tea.serve.protocol.ERROR_CODES``)."""

    def __init__(self, code: str, message: str):
        super().__init__(f"{code}: {message}")
        self.code, self.message = code, message


class PolicyClient:
    def __init__(self, url: str, token: str | None = None, timeout_s: float = 60.0, max_size: int | None = 2**26):
        headers = {"Authorization": f"Bearer {token}"} if token else None
        # entered by hand: the connection lives as long as this client (closed by close() / the with block)
        self.ws = connect(url, additional_headers=headers, open_timeout=timeout_s, max_size=max_size,
                          compression=None).__enter__()
        self.timeout_s = timeout_s
        self._ids = itertools.count(1)
        self.hello = P.unpack(self.ws.recv(timeout=timeout_s))
        if self.hello.get("type") == "error":
            self.ws.close()
            raise PolicyError(self.hello.get("code", "?"), self.hello.get("message", ""))
        if self.hello.get("protocol") != P.PROTOCOL:
            self.ws.close()
            raise PolicyError("bad_request", f"server speaks {self.hello.get('protocol')!r}, not {P.PROTOCOL}")

    def request(self, msg: dict[str, Any]) -> dict[str, Any]:
        msg = {"id": next(self._ids), **msg}
        self.ws.send(P.pack(msg))
        reply = P.unpack(self.ws.recv(timeout=self.timeout_s))
        if reply.get("type") == "error":
            raise PolicyError(reply.get("code", "?"), reply.get("message", ""))
        return reply

    def start(self, episode_id: str, instruction: str) -> list[dict[str, Any]]:
        return self.request({"type": "episode_start", "episode_id": episode_id, "instruction": instruction})["subtasks"]

    def step(self, tick: int, image: Any) -> dict[str, Any]:
        """``image``: the frame's JPEG / PNG bytes, or a BGR uint8 array (sent as a typed buffer)."""
        return self.request({"type": "step", "tick": int(tick), "image": image})

    def end(self) -> int:
        return self.request({"type": "episode_end"})["steps"]

    def close(self) -> None:
        self.ws.close()

    def __enter__(self) -> "PolicyClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class RemoteAgent:
    """The agent protocol of ``tea.method.agent`` over a ``tea-serve`` server: one connection per episode.

    ``token_env`` names the variable holding the server's token (never the token itself)."""

    uses_tea = False

    def __init__(self, components: Any = None, url: str = "ws://127.0.0.1:8765/v1/policy",
                 token_env: str | None = "TEA_SERVE_TOKEN", timeout_s: float = 60.0, jpeg_quality: int = 95):
        self.url, self.timeout_s, self.jpeg_quality = url, float(timeout_s), int(jpeg_quality)
        self.token = os.environ.get(token_env) if token_env else None
        self.name = f"remote({url})"

    def reset(self, episode) -> EpisodeState:
        client = PolicyClient(self.url, self.token, self.timeout_s)
        subtasks = client.start(episode.episode_id, episode.instruction)
        st = EpisodeState(episode, subtasks=[Subtask(**s) for s in subtasks])
        st.remote = client  # type: ignore[attr-defined]
        return st

    def act(self, state: EpisodeState, tick: int, image) -> StepRecord:
        frame = Frame.of(image, tick=tick)
        data, _ = frame.encoded("jpeg", self.jpeg_quality)
        r = state.remote.step(tick, data)
        rec = StepRecord(tick=tick, action=r["action"],
                         decision=Decision(action=r["action"], thought=(r.get("thoughts") or {}).get("decision") or "",
                                           attempts=0), states=list(state.states))
        rec.alarm, rec.s_plus, rec.s_minus = r.get("alarm"), r.get("s_plus"), r.get("s_minus")
        rec.timings["server_ms"] = r.get("server_ms")
        return rec

    def finish(self, state: EpisodeState) -> None:
        """Called by the episode loop when the episode is over (``tea.runtime.loop.run_episode``)."""
        client = getattr(state, "remote", None)
        if client is not None:
            try:
                client.end()
            finally:
                client.close()

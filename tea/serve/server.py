"""The websocket shell around ``tea.serve.policy`` (docs/serving.md): ``ws://HOST:PORT/v1/policy``, ``GET /healthz``,
bearer-token auth, message and frame limits, per-step deadlines, idle sessions, a session cap and a draining stop.

One connection is one session, its messages handled in order; the agent's blocking calls run on a thread pool, so
sessions step concurrently and share the models. Compression is off: frames are JPEG already, and a deflate bomb
is one less thing to bound.
"""

from __future__ import annotations

import asyncio
import hmac
import ipaddress
import json
import logging
import socket
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from http import HTTPStatus
from typing import Annotated, Any, Callable

import annotated_types as at
from pydantic import Strict, TypeAdapter, ValidationError
from websockets.asyncio.server import serve

from tea.core import secrets
from tea.core.errors import ConfigError, FatalError
from tea.core.params import ONE_UP, POS, dataclass_entries
from tea.method.agent import PlanFailed
from tea.runtime.config import allowed
from tea.serve import protocol as P
from tea.serve.policy import Policy, Session, StepRefused, reply_fields

log = logging.getLogger("tea.serve")


@dataclass
class ServeSettings:
    """``serve:`` of conf/serve.yaml (docs/serving.md). None of these changes a result. Each is checked against its
    annotation (type and range) as the run's schema checks a key, with the same one-line message."""

    host: str = "127.0.0.1"
    port: Annotated[int, at.Interval(ge=0, le=65535)] = 8765
    token_env: str | None = "TEA_SERVE_TOKEN"
    max_message_bytes: Annotated[int, ONE_UP] = 8 * 1024 * 1024
    max_frame_pixels: Annotated[int, ONE_UP] = 16_000_000
    step_timeout_s: Annotated[float, POS] = 30.0
    idle_s: Annotated[float, POS] = 300.0
    max_sessions: Annotated[int, ONE_UP] = 32
    drain_s: Annotated[float, POS] = 10.0
    labels: bool = False

    def __post_init__(self) -> None:
        for name, tp in dataclass_entries(ServeSettings):
            try:
                TypeAdapter(Annotated[tp, Strict()]).validate_python(getattr(self, name))
            except ValidationError:
                raise ConfigError(f"serve.{name}", getattr(self, name), allowed(tp)) from None


def bearer_ok(header: str | None, token: str) -> bool:
    """``Authorization: Bearer <token>``, compared in constant time."""
    if not header or not header.startswith("Bearer "):
        return False
    return hmac.compare_digest(header[len("Bearer "):].encode(), token.encode())


def read_token(settings: ServeSettings, environ: dict[str, str]) -> str | None:
    """The token from ``serve.token_env`` (registered as a secret: never printed or written); without one only a
    loopback address may be bound, which is refused with one line otherwise."""
    token = environ.get(settings.token_env) if settings.token_env else None
    if token:
        secrets.register(token)
        return token
    try:
        loopback = settings.host == "localhost" or ipaddress.ip_address(settings.host).is_loopback
    except ValueError:  # a host name
        loopback = False
    if not loopback:
        raise FatalError(f"config error: serve.host={settings.host} is reachable from other machines: set a token "
                         f"in ${settings.token_env or 'TEA_SERVE_TOKEN'} (serve.token_env) or bind 127.0.0.1")
    return None


class PolicyServer:
    def __init__(self, policy: Policy, settings: ServeSettings, token: str | None):
        self.policy, self.settings, self.token = policy, settings, token
        self.pool = ThreadPoolExecutor(max_workers=settings.max_sessions + 4, thread_name_prefix="tea-serve")
        self.sessions = 0
        self.in_flight = 0
        self.draining = False
        self.port: int | None = None
        self._hello = P.pack(P.hello(policy.agent.name, policy.config_hash, policy.stand_in,
                                     settings.max_message_bytes))

    # ------------------------------------------------------------------ HTTP: health, path, auth
    async def process_request(self, connection, request):
        path = request.path.split("?", 1)[0]
        if path == P.HEALTH_PATH:
            resp = connection.respond(HTTPStatus.OK, json.dumps({
                "status": "draining" if self.draining else "ok", "protocol": P.PROTOCOL,
                "agent": self.policy.agent.name, "sessions": self.sessions, "stand_in": self.policy.stand_in}))
            del resp.headers["Content-Type"]
            resp.headers["Content-Type"] = "application/json"
            return resp
        if path != P.PATH:
            return connection.respond(HTTPStatus.NOT_FOUND, f"not found: the policy is at {P.PATH}\n")
        if self.token is not None and not bearer_ok(request.headers.get("Authorization"), self.token):
            return connection.respond(HTTPStatus.UNAUTHORIZED, "unauthorized: Authorization: Bearer <token>\n")
        return None

    # ------------------------------------------------------------------ one session
    async def handler(self, ws) -> None:
        if self.draining or self.sessions >= self.settings.max_sessions:
            why = "the server is shutting down" if self.draining else \
                f"{self.settings.max_sessions} sessions at once already (serve.max_sessions)"
            await ws.send(P.pack(P.error(P.BUSY, why)))
            await ws.close(1013, "busy")
            return
        self.sessions += 1
        session: Session | None = None
        why = "disconnected"
        try:
            await ws.send(self._hello)
            while True:
                if session is not None and session.ended:  # ended by a timeout: the next start is a new episode
                    session = None
                try:
                    data = await asyncio.wait_for(ws.recv(), self.settings.idle_s)
                except asyncio.TimeoutError:
                    why = "idle"
                    await ws.close(1000, f"idle for {self.settings.idle_s:g} s (serve.idle_s)")
                    return
                t0 = time.perf_counter()
                try:
                    req = P.parse_request(P.unpack(data, self.settings.max_message_bytes))
                    if self.draining:
                        raise P.ProtocolError(P.BUSY, "the server is shutting down", req.id)
                    reply, session = await self.dispatch(req, session, t0)
                except P.ProtocolError as e:
                    reply = P.error(e.code, e.message, e.request_id)
                except StepRefused as e:
                    reply = P.error(e.code, str(e), getattr(req, "id", None))
                await ws.send(P.pack(reply))
        except Exception as e:  # the connection went away (ConnectionClosed) or the socket failed
            if type(e).__name__ not in ("ConnectionClosedOK", "ConnectionClosedError", "ConnectionClosed"):
                log.warning("session ended: %s", secrets.scrub_exception(e))
        finally:
            self.sessions -= 1
            if session is not None and not session.ended:
                await self._run(self.policy.end, session, "server_stopped" if self.draining and why != "idle" else why)

    async def _run(self, fn: Callable, *args, timeout: float | None = None):
        fut = asyncio.get_running_loop().run_in_executor(self.pool, fn, *args)
        self.in_flight += 1
        try:
            return await asyncio.wait_for(asyncio.shield(fut), timeout) if timeout else await fut
        finally:
            self.in_flight -= 1

    async def dispatch(self, req: P.Request, session: Session | None, t0: float) -> tuple[dict[str, Any], Session | None]:
        if isinstance(req, P.EpisodeStart):
            if session is not None:
                raise P.ProtocolError(P.BAD_REQUEST, f"episode {session.episode.episode_id} is running: send "
                                                     "episode_end first", req.id)
            try:
                session, subtasks = await self._run(self.policy.start, req.episode_id, req.instruction)
            except PlanFailed as e:
                raise P.ProtocolError(P.INTERNAL, f"no usable subtask list: {e}", req.id) from None
            except Exception as e:
                raise P.ProtocolError(P.INTERNAL, secrets.scrub_exception(e), req.id) from None
            return {"type": "episode_started", "id": req.id, "episode_id": req.episode_id,
                    "subtasks": subtasks}, session
        if session is None:
            raise P.ProtocolError(P.NO_EPISODE, "no episode is running: send episode_start first", req.id)
        if isinstance(req, P.EpisodeEnd):
            steps = await self._run(self.policy.end, session)
            return {"type": "episode_ended", "id": req.id, "steps": steps}, None
        try:
            rec = await self._run(self.policy.step, session, req.tick, req.image, timeout=self.settings.step_timeout_s)
        except asyncio.TimeoutError:
            session.error = f"step at tick {req.tick} not answered within {self.settings.step_timeout_s:g} s"
            await self._run(self.policy.end, session, "timeout")
            raise P.ProtocolError(P.TIMEOUT, f"{session.error} (serve.step_timeout_s): the episode is ended and "
                                             "recorded; start a new one", req.id) from None
        except StepRefused:
            raise
        except Exception as e:  # a model service that failed after its retries, an agent bug: this step only
            raise P.ProtocolError(P.INTERNAL, secrets.scrub_exception(e), req.id) from None
        reply = {"type": "action", "id": req.id, **reply_fields(rec, self.policy.agent.uses_tea),
                 "server_ms": round((time.perf_counter() - t0) * 1000.0, 3)}
        return reply, session

    # ------------------------------------------------------------------ the server's life
    async def serve(self, stop: asyncio.Event, on_ready: Callable[[int], None] | None = None) -> None:
        s = self.settings
        # a message past max_message_bytes gets too_large and the session goes on, up to this transport limit; past
        # it websockets closes the connection (1009, "message too big"): one buffered message per session at most
        async with serve(self.handler, s.host, s.port, process_request=self.process_request,
                         max_size=max(4 * s.max_message_bytes, 32 * 2**20), max_queue=1, compression=None,
                         family=socket.AF_INET6 if ":" in s.host else socket.AF_INET) as server:
            self.port = server.sockets[0].getsockname()[1]
            if on_ready is not None:
                on_ready(self.port)
            await stop.wait()
            self.draining = True  # new sessions and requests get busy; steps in flight finish
            deadline = time.monotonic() + s.drain_s
            while self.in_flight and time.monotonic() < deadline:
                await asyncio.sleep(0.02)
            server.close(close_connections=True)
            await server.wait_closed()
        self.pool.shutdown(wait=False, cancel_futures=True)

"""What a reply must be: a whole chat completion with text content, or a ``ServiceFault`` (pure functions over
the body's bytes, so every way a 200 can be wrong is tested without a server).

Faults: a body that is not JSON (nested too deep included), a 200 without usable content (no choices, no message,
``content`` missing or null, an ``error`` object), usage figures that are not token counts, text that is not valid
Unicode (a lone surrogate ``\\ud800``), whatever else reading the body raises; ``IncompleteReply`` for a
``finish_reason`` outside the accepted ones (``length``: cut at ``max_tokens``; ``content_filter``: withheld). A
reply without a ``finish_reason`` is taken as whole (such a server cannot say).
"""

from __future__ import annotations

import email.utils
import json
import time

MAX_TOKENS_COUNT = 10**12  # a usage figure above this is not a token count


class ServiceFault(Exception):
    """One attempt failed for a reason a retry may cure; ``status`` / ``retry_after``: the HTTP answer's, if any."""

    def __init__(self, message: str, status: int | None = None, retry_after: float | None = None,
                 timed_out: bool = False):
        super().__init__(message)
        self.status, self.retry_after, self.timed_out = status, retry_after, timed_out
        self.delay = 0.0  # the pause before the next attempt (for the retry's log line)


class IncompleteReply(ServiceFault):
    """A 200 whose reply was cut short (``finish_reason`` ``length``, ``content_filter``, ...)."""

    def __init__(self, message: str, finish_reason: str):
        super().__init__(message)
        self.finish_reason = finish_reason


def retry_after_seconds(value: str | None) -> float | None:
    """A ``Retry-After`` header (seconds, or an HTTP date) as seconds from now; ``None`` when absent or unreadable."""
    try:
        return max(0.0, float(value)) if value else None
    except ValueError:
        pass
    try:
        return max(0.0, email.utils.parsedate_to_datetime(value).timestamp() - time.time())
    except (TypeError, ValueError, AttributeError):
        return None


def parse_reply(raw: bytes, finish_reasons: "tuple[str, ...] | list[str]" = ("stop",)
                ) -> tuple[str, int, int, str, str | None]:
    """A 2xx body -> (text, prompt_tokens, completion_tokens, model, system_fingerprint or None); ``ServiceFault``
    unless it is a whole chat completion with text content (``IncompleteReply``: ``finish_reason`` not accepted)."""
    try:
        try:
            body = json.loads(raw)
        except RecursionError:
            raise ServiceFault(f"reply body is JSON nested too deep to read ({len(raw)} bytes)") from None
        except ValueError:  # UnicodeDecodeError included
            raise ServiceFault(f"reply body is not JSON ({len(raw)} bytes)") from None
        if not isinstance(body, dict):
            raise ServiceFault(f"reply body is {type(body).__name__}, not an object")
        if body.get("error"):
            raise ServiceFault(f"error object in a 2xx reply: {ascii(body['error'])[:200]}")
        choices = body.get("choices")
        if not isinstance(choices, list) or not choices:
            raise ServiceFault("no choices in reply body")
        message = choices[0].get("message") if isinstance(choices[0], dict) else None
        if not isinstance(message, dict):
            raise ServiceFault("first choice has no message")
        text = message.get("content")
        if not isinstance(text, str):  # missing or null (a refusal, a server fault): nothing to judge
            raise ServiceFault(f"message content is {type(text).__name__}, not text")
        reason = choices[0].get("finish_reason")
        if reason is not None and reason not in tuple(finish_reasons):
            name = ascii(reason)[1:-1][:60] if isinstance(reason, str) else ascii(reason)[:60]
            raise IncompleteReply(f"reply not whole: finish_reason={name} (finish_reasons accepts "
                                  f"{', '.join(finish_reasons)})", name)
        usage = body.get("usage") if isinstance(body.get("usage"), dict) else {}
        model = body.get("model") if isinstance(body.get("model"), str) else ""
        fp = body.get("system_fingerprint")
        fp = _utf8(fp, "system_fingerprint") if isinstance(fp, str) and fp else None
        return (_utf8(text, "message content"), _tokens(usage, "prompt_tokens"), _tokens(usage, "completion_tokens"),
                _utf8(model, "model name"), fp)
    except ServiceFault:
        raise
    except Exception as e:  # TypeError, OverflowError, ...: a fault of the service, never a run error
        raise ServiceFault(f"unreadable reply body ({len(raw)} bytes): {type(e).__name__}") from None


def _tokens(usage: dict, field: str) -> int:
    v = usage.get(field)
    if v is None:
        return 0
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= MAX_TOKENS_COUNT or v != int(v):
        raise ServiceFault(f"usage.{field} is not a token count: {ascii(v)[:60]}")
    return int(v)


def _utf8(value: str, what: str) -> str:
    try:
        value.encode("utf-8")
    except UnicodeEncodeError:  # a lone surrogate (\ud800) from a JSON escape: no file or cache could hold it
        raise ServiceFault(f"{what} is not valid Unicode (a lone surrogate)") from None
    return value

"""Secrets come from environment variables only; this module is the one redaction path for every string that
leaves the process.

- ``redact(obj)``: a copy of a plain container with secret-looking keys' values replaced and every string scrubbed
  (configs before they are saved, printed or sent to a tracker).
- ``scrub(text)``: every known secret value (registered from the environment, the command line and the config) and
  every secret-looking pattern (``Bearer ...``, ``sk-...``, ``api_key=...``) replaced. Used by the JSON/text writer,
  the error records, the log record factory, the console streams and the tracker wrapper.
- ``install()``: registers the command line's secrets and puts ``scrub`` on logging, stdout/stderr and uncaught
  tracebacks (called by ``run.py`` before Hydra parses anything, so Hydra's own messages are covered too).
- ``override_dirname``: the ``${tea_dirname:...}`` resolver for multirun folders, without secret-looking keys;
  ``RedactHydraFiles``: a Hydra callback that scrubs the ``multirun.yaml`` Hydra saves with the raw overrides.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import sys
import threading
import traceback
from pathlib import Path
from typing import Any, Iterable

_SECRET_KEY = re.compile(r"(api[_-]?key|token|secret|password|passwd|authorization|credentials?)$", re.I)
_ENV_NAME = re.compile(r"(_env|_env_var|_variable)$", re.I)  # names of variables are fine to keep
_SECRET_ENV = re.compile(r"(API_?KEY|TOKEN|SECRET|PASSWORD|PASSWD|ACCESS_KEY|CREDENTIALS?)$", re.I)
REDACTED = "***redacted***"
MIN_SECRET_LEN = 6  # shorter values ("1", "true", "none") are not secrets worth a global replace

# Patterns that look like credentials whatever their origin (a server that echoes a header back, say).
_PATTERNS: list[tuple[re.Pattern[str], str]] = [
    (re.compile(r"(?i)\b(bearer|basic)(\s+)[A-Za-z0-9._~+/=\-]{6,}"), r"\1\2" + REDACTED),
    (re.compile(r"\bsk-[A-Za-z0-9_\-]{12,}"), REDACTED),
    (re.compile(r"""(?i)(?<![A-Za-z0-9])((?:api[_-]?key|x-api-key|password|passwd|secret|access[_-]?token)"""
                r"""["']?\s*[:=]\s*["']?)(?!\*\*\*)([^\s"',;}\]\)]{6,})"""), r"\1" + REDACTED),
]

# What each pattern cannot match without (in the case-folded text for the case-insensitive ones): a text without any of
# them skips that pattern's scan (a regex scan of an episode's steps file costs ~12 ms; ``in`` checks ~0.1 ms).
_TRIGGERS: list[tuple[bool, tuple[str, ...]]] = [
    (True, ("bearer", "basic")),
    (False, ("sk-",)),
    (True, ("api", "passw", "secret", "access")),
]
assert len(_TRIGGERS) == len(_PATTERNS)

_secrets: set[str] = set()
_lock = threading.Lock()
_ordered: list[str] = []  # longest first, so a secret that contains another is replaced whole


def is_secret_key(key: str) -> bool:
    """Does this (dotted) config key name a secret? ``vlm.extra_body.api_key`` yes, ``vlm.api_key_env`` no."""
    last = str(key).lstrip("+~").split(".")[-1]
    return bool(_SECRET_KEY.search(last)) and not _ENV_NAME.search(last)


def register(*values: Any) -> None:
    """Remember secret values so that ``scrub`` replaces them wherever they show up."""
    global _ordered
    with _lock:
        n = len(_secrets)
        for v in values:
            if isinstance(v, str):
                v = v.strip().strip("'\"")
                if len(v) >= MIN_SECRET_LEN and v != REDACTED:
                    _secrets.add(v)
        if len(_secrets) != n:
            _ordered = sorted(_secrets, key=len, reverse=True)


def register_environment(environ: dict[str, str] | None = None, names: Iterable[str] = ()) -> None:
    """Values of secret-looking variables (``*_API_KEY``, ``*_TOKEN``, ...) and of the variables named."""
    env = os.environ if environ is None else environ
    register(*(v for k, v in env.items() if _SECRET_ENV.search(k)))
    register(*(env.get(n, "") for n in names if n))


def register_argv(argv: Iterable[str]) -> None:
    """Values of overrides such as ``+vlm.extra_body.api_key=sk-...`` (each value of a sweep list too)."""
    for arg in argv:
        key, sep, value = str(arg).partition("=")
        if sep and is_secret_key(key):
            register(value, *value.strip("[]()").split(","))


def register_config(obj: Any) -> None:
    """Values under secret-looking keys, and the variables that ``*_env`` keys name (``api_key_env``)."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            if isinstance(k, str) and isinstance(v, str):
                if is_secret_key(k):
                    register(v)
                elif _ENV_NAME.search(k) and _SECRET_KEY.search(k[: _ENV_NAME.search(k).start()]):
                    register(os.environ.get(v, ""))
            register_config(v)
    elif isinstance(obj, list):
        for v in obj:
            register_config(v)


def scrub(text: Any) -> Any:
    """``text`` with every registered secret and every credential-looking pattern replaced (non-str unchanged)."""
    if not isinstance(text, str) or not text:
        return text
    for s in _ordered:
        if s in text:
            text = text.replace(s, REDACTED)
    low = None
    for (pat, repl), (fold, words) in zip(_PATTERNS, _TRIGGERS):
        if fold and low is None:
            low = text.casefold()  # casefold: what (?i) matches ("ſ" is an s to it)
        hay = low if fold else text
        if any(w in hay for w in words):
            text = pat.sub(repl, text)
            low = None  # the text changed
    return text


def scrub_obj(obj: Any) -> Any:
    """A copy of a plain container with every string (keys included) scrubbed."""
    if isinstance(obj, dict):
        return {scrub(k): scrub_obj(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [scrub_obj(v) for v in obj]
    return scrub(obj)


def redact(obj: Any) -> Any:
    """A copy of a plain container with secret-looking values replaced (keys ending in _env are kept) and every
    other string scrubbed."""
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if isinstance(k, str) and is_secret_key(k) and v not in (None, ""):
                out[k] = REDACTED
            else:
                out[k] = redact(v)
        return out
    if isinstance(obj, list):
        return [redact(v) for v in obj]
    return scrub(obj)


def redact_argv(argv: Iterable[str]) -> list[str]:
    """Command-line overrides with secret-looking keys' values replaced (``+vlm.extra_body.api_key=***``)."""
    out = []
    for arg in argv:
        key, sep, _ = str(arg).partition("=")
        out.append(f"{key}={REDACTED}" if sep and is_secret_key(key) else scrub(str(arg)))
    return out


@contextlib.contextmanager
def redacted_argv():
    """``sys.argv`` with secret overrides redacted while the block runs (wandb records the command line)."""
    saved = list(sys.argv)
    sys.argv[1:] = redact_argv(saved[1:])
    try:
        yield
    finally:
        sys.argv[:] = saved


def scrub_text(text: str, secrets: list[str]) -> str:
    """Replace the given values (kept for callers that hold their own secret list)."""
    for s in secrets:
        if s and len(s) >= MIN_SECRET_LEN:
            text = text.replace(s, REDACTED)
    return scrub(text)


def scrub_exception(exc: BaseException) -> str:
    return scrub(f"{type(exc).__name__}: {exc}")


# --------------------------------------------------------------------------- process-wide choke points


class _ScrubbingStream:
    """A text stream that scrubs what is written, delegating everything else to the wrapped stream."""

    def __init__(self, inner):
        self._inner = inner

    def write(self, s):
        self._inner.write(scrub(s))
        return len(s)

    def writelines(self, lines):
        for line in lines:
            self.write(line)

    def __getattr__(self, name):
        return getattr(self._inner, name)


_installed = {"logging": False, "streams": False}


def install_logging() -> None:
    """Scrub every log record when it is made, whichever logger or handler it goes to (idempotent)."""
    if _installed["logging"]:
        return
    old = logging.getLogRecordFactory()

    def factory(*args, **kwargs):
        rec = old(*args, **kwargs)
        try:
            msg = rec.getMessage()
        except Exception:  # a malformed record: let the handler report it as usual
            return rec
        clean = scrub(msg)
        if clean != msg:
            rec.msg, rec.args = clean, None
        if rec.exc_info and rec.exc_info[0] is not None:
            text = "".join(traceback.format_exception(*rec.exc_info)).rstrip("\n")
            rec.exc_text = scrub(text)
        return rec

    logging.setLogRecordFactory(factory)
    _installed["logging"] = True


def install_streams() -> None:
    """Scrub stdout, stderr and uncaught tracebacks (idempotent)."""
    if _installed["streams"]:
        return
    if not isinstance(sys.stdout, _ScrubbingStream):
        sys.stdout = _ScrubbingStream(sys.stdout)
    if not isinstance(sys.stderr, _ScrubbingStream):
        sys.stderr = _ScrubbingStream(sys.stderr)

    def hook(tp, value, tb):
        sys.stderr.write("".join(traceback.format_exception(tp, value, tb)))

    sys.excepthook = hook
    _installed["streams"] = True


def install(argv: Iterable[str] | None = None) -> None:
    """Everything a command-line entry point needs, before Hydra parses the overrides."""
    register_environment()
    register_argv(sys.argv[1:] if argv is None else argv)
    install_logging()
    install_streams()
    register_resolvers()


# --------------------------------------------------------------------------- Hydra: folder names and saved files


def override_dirname(overrides: Any, exclude_keys: Any = ()) -> str:
    """Hydra's ``job.override_dirname`` (sorted ``key=value`` joined by commas), leaving out the excluded keys and
    every secret-looking key, so a key never becomes a folder name."""
    exclude = {str(k) for k in (exclude_keys or ())}
    lines = []
    for o in overrides or ():
        o = str(o)
        key = o.partition("=")[0].lstrip("+~")
        if key in exclude or is_secret_key(key):
            continue
        lines.append(scrub(o))
    return ",".join(sorted(lines))


def register_resolvers() -> None:
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("tea_dirname"):
        OmegaConf.register_new_resolver("tea_dirname", override_dirname)


def scrub_file(path: Path | str) -> bool:
    """Rewrite a text file with its secrets scrubbed (atomically); True when something was replaced."""
    from tea.jsonio import atomic_write_text

    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return False
    clean = scrub(text)
    if clean == text:
        return False
    atomic_write_text(p, clean)
    return True


class RedactHydraFiles:
    """Hydra saves the raw overrides (keys included) in ``<sweep dir>/multirun.yaml`` before the first job runs;
    this Hydra callback (``hydra.callbacks`` in config.yaml) scrubs that file at every job start and at the end of
    the sweep. A plain class with Hydra's callback methods, so importing this module does not import Hydra."""

    def _scrub(self, config: Any) -> None:
        try:
            register_argv(list(config.hydra.overrides.task))
            scrub_file(Path(str(config.hydra.sweep.dir)) / "multirun.yaml")
        except Exception:  # never fail a job over this; the file is scrubbed again at the sweep's end
            pass

    def on_run_start(self, config: Any, **kwargs: Any) -> None:
        pass

    def on_run_end(self, config: Any, **kwargs: Any) -> None:
        pass

    def on_multirun_start(self, config: Any, **kwargs: Any) -> None:
        pass

    def on_job_start(self, config: Any, **kwargs: Any) -> None:
        self._scrub(config)

    def on_job_end(self, config: Any, job_return: Any = None, **kwargs: Any) -> None:
        self._scrub(config)

    def on_multirun_end(self, config: Any, **kwargs: Any) -> None:
        self._scrub(config)

    def on_compose_config(self, config: Any, **kwargs: Any) -> None:
        pass

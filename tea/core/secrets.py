"""Secrets come from environment variables only; this module is the one redaction path for every string that
leaves the process.

``scrub`` replaces every known secret value (registered from the environment, the command line and the config; a
URL's credentials too, ``url_secrets``) and every secret-looking pattern (``Bearer ...``, ``sk-...``,
``api_key=...``, a URL's password, credential-like query parameters); the JSON/text writer, the error records and
the tracker wrapper use it. ``redact`` also replaces the values of secret-looking keys (configs before they are
saved, printed or sent). ``install()``, called by ``run.py`` before Hydra parses anything, puts ``scrub`` on logging,
stdout/stderr and uncaught tracebacks. ``override_dirname`` (the ``${tea_dirname:...}`` resolver) and
``RedactHydraFiles`` keep secrets out of multirun folder names and of the ``multirun.yaml`` Hydra saves.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import logging
import os
import re
import sys
import threading
import traceback
from pathlib import Path
from typing import Any, Iterable
from urllib.parse import unquote, urlsplit, urlunsplit


from tea.core.atomic import write_text_atomic

_SECRET_KEY = re.compile(r"(api[_-]?key|token|secret|password|passwd|authorization|credentials?)$", re.I)
_ENV_NAME = re.compile(r"(_env|_env_var|_variable)$", re.I)  # names of variables are fine to keep
_SECRET_ENV = re.compile(r"(API_?KEY|TOKEN|SECRET|PASSWORD|PASSWD|ACCESS_KEY|CREDENTIALS?)$", re.I)
REDACTED = "***redacted***"
MIN_SECRET_LEN = 6  # shorter values ("1", "true", "none") are not secrets worth a global replace
MIN_USER_TOKEN_LEN = 16  # a URL user name without a password is a secret only when it looks like a token

# Query parameters that carry credentials (``?api_key=...``, ``&token=...``, a signed URL's ``sig=``).
_QUERY_NAMES = (r"api[_-]?key|apikey|x-api-key|key|token|access[_-]?token|auth|auth[_-]?token|password|passwd|pwd"
                r"|secret|client[_-]?secret|sig|signature|credentials?|session[_-]?(?:id|token)?")
_CRED_QUERY = re.compile(rf"(?i)^(?:{_QUERY_NAMES})$")
_URL = re.compile(r"\b[A-Za-z][A-Za-z0-9+.\-]*://[^\s\"'<>,]+")

# Patterns that look like credentials whatever their origin (a server that echoes a header back, say), each with
# what it cannot match without (in the case-folded text when ``fold``): a text without any of them skips that
# pattern's scan (a regex scan of an episode's steps file costs ~12 ms; ``in`` checks ~0.1 ms).
_PATTERNS: list[tuple[re.Pattern[str], str, bool, tuple[str, ...]]] = [  # (pattern, replacement, fold, words)
    (re.compile(r"(?i)\b(bearer|basic)(\s+)[A-Za-z0-9._~+/=\-]{6,}"), r"\1\2" + REDACTED, True, ("bearer", "basic")),
    (re.compile(r"\bsk-[A-Za-z0-9_\-]{12,}"), REDACTED, False, ("sk-",)),
    (re.compile(r"""(?i)(?<![A-Za-z0-9])((?:api[_-]?key|x-api-key|password|passwd|secret|access[_-]?token)"""
                r"""["']?\s*[:=]\s*["']?)(?!\*\*\*)([^\s"',;}\]\)]{6,})"""), r"\1" + REDACTED,
     True, ("api", "passw", "secret", "access")),
    # a URL's password, whatever its length: http://user:PASS@host -> http://user:***redacted***@host
    (re.compile(r"(?i)\b([a-z][a-z0-9+.\-]*://[^/\s:@?#]*:)(?!\*\*\*)[^/\s@?#]+@"), r"\1" + REDACTED + "@",
     False, ("://",)),
    # credential-like query parameters, whatever their length: ?api_key=abc&x=1 -> ?api_key=***redacted***&x=1
    (re.compile(rf"(?i)([?&;](?:{_QUERY_NAMES})=)(?!\*\*\*)[^&#;,\s\"'<>()\[\]{{}}]+"), r"\1" + REDACTED,
     False, ("=",)),
]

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


def url_secrets(text: Any) -> list[str]:
    """The credentials in a URL string: its userinfo password (as written and percent-decoded), a token-like user
    name without a password, and the values of credential-like query parameters. Not a URL: []."""
    if not isinstance(text, str) or "://" not in text:
        return []
    out: list[str] = []
    for m in _URL.finditer(text.strip().strip("'\"")):
        try:
            u = urlsplit(m.group(0))
            user, password = u.username, u.password
        except ValueError:  # a bad port or bracket: not a URL we can take apart (the scrub patterns still apply)
            continue
        if password:
            out += [password, unquote(password)]
        elif user and len(user) >= MIN_USER_TOKEN_LEN:
            out += [user, unquote(user)]
        for part in u.query.split("&"):
            name, sep, value = part.partition("=")
            if sep and value and _CRED_QUERY.match(unquote(name)):
                out += [value, unquote(value)]
    return out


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
        register(*url_secrets(str(arg)))  # a URL with credentials, under any key (vlm.base_url=http://u:p@h/v1)


def register_config(obj: Any) -> None:
    """Values under secret-looking keys, the variables that ``*_env`` keys name (``api_key_env``), and the
    credentials of every URL in any string value (``url_secrets``)."""
    if isinstance(obj, str):
        register(*url_secrets(obj))
    elif isinstance(obj, dict):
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
    for pat, repl, fold, words in _PATTERNS:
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
        return {k: REDACTED if isinstance(k, str) and is_secret_key(k) and v not in (None, "") else redact(v)
                for k, v in obj.items()}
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


@functools.cache  # once per process
def install_logging() -> None:
    """Scrub every log record when it is made, whichever logger or handler it goes to (idempotent)."""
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


@functools.cache
def install_streams() -> None:
    """Scrub stdout, stderr and uncaught tracebacks (idempotent)."""
    if not isinstance(sys.stdout, _ScrubbingStream):
        sys.stdout = _ScrubbingStream(sys.stdout)
    if not isinstance(sys.stderr, _ScrubbingStream):
        sys.stderr = _ScrubbingStream(sys.stderr)

    def hook(tp, value, tb):
        sys.stderr.write("".join(traceback.format_exception(tp, value, tb)))

    sys.excepthook = hook


def install(argv: Iterable[str] | None = None) -> None:
    """Everything a command-line entry point needs, before Hydra parses the overrides."""
    register_environment()
    register_argv(sys.argv[1:] if argv is None else argv)
    install_logging()
    install_streams()
    register_resolvers()


# --------------------------------------------------------------------------- Hydra: folder names and saved files


NAME_MAX = 255  # bytes in one folder name on the usual file systems
_NOISY_FLOAT = re.compile(r"(?<![\w.])-?\d+\.\d+(?:[eE][-+]?\d+)?(?![\w.])")
_UNSAFE = re.compile(r"[%/\x00-\x1f\x7f]")


def strip_url_credentials(text: str) -> str:
    """Every URL in ``text`` without its userinfo and without credential-like query parameters (the host, port,
    path and other parameters stay): ``http://u:p@h:8000/v1?key=k&x=1`` -> ``http://h:8000/v1?x=1``."""

    def clean(m: re.Match) -> str:
        try:
            u = urlsplit(m.group(0))
        except ValueError:
            return REDACTED  # cannot be taken apart: nothing of it goes into a name
        query = "&".join(p for p in u.query.split("&") if not _CRED_QUERY.match(unquote(p.partition("=")[0])))
        return urlunsplit((u.scheme, u.netloc.rpartition("@")[2], u.path, query, u.fragment))

    return _URL.sub(clean, text)


def _round_noise(m: re.Match) -> str:
    """A long float in a folder name is rounded to 6 significant digits: ``0.30000000000000004`` -> ``0.3`` (a
    sweep's ``range`` of floats), ``0.5439321535345922`` -> ``0.543932`` (an Optuna sample: two samples still almost
    never share a folder); literals of 8 digits or fewer stay as written, so ``1.10`` is not made ``1.1``."""
    lit = m.group(0)
    if sum(c.isdigit() for c in lit.split("e")[0].split("E")[0]) <= 8:
        return lit
    short = f"{float(lit):.6g}"
    return short if ("." in short or "e" in short) else short + ".0"


def _dirname_value(value: str) -> str:
    value = _NOISY_FLOAT.sub(_round_noise, scrub(strip_url_credentials(value)))
    # one job, one folder: "/" would nest folders; "%" is encoded too so that the encoding stays one-to-one
    return _UNSAFE.sub(lambda m: f"%{ord(m.group(0)):02X}", value)


def override_dirname(overrides: Any, exclude_keys: Any = ()) -> str:
    """Hydra's ``job.override_dirname`` (sorted ``key=value`` joined by commas), leaving out the excluded keys,
    every secret-looking key and every URL's credentials, so a secret never becomes a folder name. ``/`` (and
    ``%``) in a value are percent-encoded, so a value never nests folders; float noise is rounded away. A name
    longer than a folder name may be keeps its first part and a hash of the whole."""
    exclude = {str(k) for k in (exclude_keys or ())}
    lines = []
    for o in overrides or ():
        o = str(o)
        key, sep, value = o.partition("=")
        if key.lstrip("+~") in exclude or is_secret_key(key.lstrip("+~")):
            continue
        lines.append(_dirname_value(key) + sep + _dirname_value(value))
    name = ",".join(sorted(lines))
    if len(name.encode("utf-8")) > NAME_MAX:
        digest = hashlib.sha256(name.encode("utf-8")).hexdigest()[:12]
        name = name.encode("utf-8")[: NAME_MAX - 13].decode("utf-8", "ignore") + "-" + digest
    return name


def register_resolvers() -> None:
    from omegaconf import OmegaConf  # here, not at the top: the vocabulary (tea.core) imports this module

    if not OmegaConf.has_resolver("tea_dirname"):
        OmegaConf.register_new_resolver("tea_dirname", override_dirname)


def scrub_file(path: Path | str) -> bool:
    """Rewrite a text file with its secrets scrubbed (atomically); True when something was replaced."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return False
    clean = scrub(text)
    if clean == text:
        return False
    write_text_atomic(p, clean)
    return True


class RedactHydraFiles:
    """Hydra saves the raw overrides (keys included) in ``<sweep dir>/multirun.yaml`` before the first job runs;
    this Hydra callback (``hydra.callbacks`` in config.yaml) scrubs that file at every job start and at the end of
    the sweep. A plain class with Hydra's callback methods, so importing this module does not import Hydra."""

    def _scrub(self, config: Any, **kwargs: Any) -> None:
        with contextlib.suppress(Exception):  # never fail a job: the file is scrubbed again at the sweep's end
            register_argv(list(config.hydra.overrides.task))
            scrub_file(Path(str(config.hydra.sweep.dir)) / "multirun.yaml")

    def _nothing(self, config: Any, **kwargs: Any) -> None:
        pass

    on_job_start = on_job_end = on_multirun_end = _scrub
    on_run_start = on_run_end = on_multirun_start = on_compose_config = _nothing

"""A scripted OpenAI-compatible chat server on 127.0.0.1, for the LLM tests (no network).

Each POST to /chat/completions pops the next scripted ``Reply`` (status, body, headers, an
optional delay before answering) and records the request (headers and JSON body). When the
script runs out, it answers 599 so that an unexpected extra request fails the test loudly.
"""

from __future__ import annotations

import json
import socket
import threading
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any, Callable, Optional


@dataclass
class Reply:
    """One scripted answer."""

    status: int = 200
    body: Any = None
    headers: dict[str, str] = field(default_factory=dict)
    delay_s: float = 0.0


def chat(content: Optional[str], model: str = "google/gemma-3-4b-it") -> Reply:
    """A 200 chat completion whose message content is ``content``."""
    return Reply(200, {"id": "chatcmpl-test", "object": "chat.completion", "model": model,
                       "choices": [{"index": 0, "finish_reason": "stop",
                                    "message": {"role": "assistant", "content": content}}]})


def waypoints_json(points) -> str:
    return json.dumps({"waypoints": [[float(c) for c in p] for p in points]})


@dataclass
class Seen:
    """One request the server received."""

    path: str
    headers: dict[str, str]
    body: Any


class ScriptedServer:
    """Context manager: ``with ScriptedServer([chat("..."), Reply(500)]) as server: server.base_url``.

    ``gate(body)``, when given, sees each request body first; a Reply it returns is sent instead of
    the script's next one (which stays queued), as a server that refuses a request before any work.
    """

    def __init__(self, script: list[Reply] | None = None,
                 gate: Optional[Callable[[Any], Optional[Reply]]] = None) -> None:
        self.script: list[Reply] = list(script or [])
        self.gate = gate
        self.requests: list[Seen] = []
        self._lock = threading.Lock()
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: Any) -> None:  # keep pytest's output clean
                pass

            def do_POST(self) -> None:
                length = int(self.headers.get("Content-Length", 0))
                raw = self.rfile.read(length)
                try:
                    body = json.loads(raw)
                except ValueError:
                    body = raw.decode("utf-8", "replace")
                with outer._lock:
                    outer.requests.append(Seen(self.path, dict(self.headers.items()), body))
                    reply = outer.gate(body) if outer.gate is not None else None
                    if reply is None:
                        reply = outer.script.pop(0) if outer.script else Reply(599, {"error": "script exhausted"})
                if reply.delay_s:
                    threading.Event().wait(reply.delay_s)
                payload = reply.body if isinstance(reply.body, (str, bytes)) else json.dumps(reply.body)
                data = payload.encode() if isinstance(payload, str) else payload
                try:
                    self.send_response(reply.status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    for key, value in reply.headers.items():
                        self.send_header(key, value)
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass  # the client gave up (a read-timeout test)

        self._server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._server.daemon_threads = True
        self._server.block_on_close = False
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05},
                                        daemon=True)

    @property
    def base_url(self) -> str:
        host, port = self._server.server_address[:2]
        return f"http://{host}:{port}/v1"

    def push(self, *replies: Reply) -> None:
        with self._lock:
            self.script.extend(replies)

    def __enter__(self) -> "ScriptedServer":
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._server.shutdown()
        self._server.server_close()


def llama_cpp_gate(body: Any) -> Optional[Reply]:
    """llama-cpp-python 0.3.x's server: a response_format type other than text/json_object is a 500.

    The body is the one that server sends (captured from llama-cpp-python 0.3.36); a json_object
    response_format must carry its schema as a JSON object under "schema".
    """
    fmt = body.get("response_format") if isinstance(body, dict) else None
    if fmt is None:
        return None
    kind = fmt.get("type")
    if kind not in ("text", "json_object") or ("schema" in fmt and not isinstance(fmt["schema"], dict)):
        message = ("1 validation error:\n  {'type': 'literal_error', 'loc': ('body', 'response_format', 'type'), "
                   "'msg': \"Input should be 'text' or 'json_object'\", 'input': '" + str(kind) + "'}")
        return Reply(500, {"error": {"message": message, "type": "internal_server_error", "param": None,
                                     "code": None}})
    return None


def closed_port_url() -> str:
    """A base URL on 127.0.0.1 where nothing listens (connection refused)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"http://127.0.0.1:{port}/v1"


class SleepRecorder:
    """An injected ``sleep`` that records the waits instead of waiting."""

    def __init__(self) -> None:
        self.waits: list[float] = []

    def __call__(self, seconds: float) -> None:
        self.waits.append(seconds)


FAKE_KEY = "sk-or-v1-FAKE0123456789abcdefDEADBEEF"
KEY_ENV = "RL_SAR_TEST_LLM_KEY"


def make_client(base_url: str, *, key: Optional[str] = FAKE_KEY, seed: int = 0, **overrides: Any):
    """A ChatClient on ``base_url`` with short timeouts, a recorded sleep and a seeded jitter rng.

    Returns (client, sleep_recorder). The key is given through an injected environment.
    """
    import numpy as np

    from rl_sar.llm.client import ChatClient
    from rl_sar.llm.config import LLMConfig

    settings: dict[str, Any] = dict(base_url=base_url, api_key_env=KEY_ENV, connect_timeout_s=0.5,
                                    read_timeout_s=0.3, max_attempts=3, backoff_base_s=0.1,
                                    backoff_max_s=1.0, retry_after_max_s=5.0)
    settings.update(overrides)
    sleeper = SleepRecorder()
    environ = {KEY_ENV: key} if key is not None else {}
    client = ChatClient(LLMConfig(**settings), rng=np.random.default_rng(seed), sleep=sleeper, environ=environ)
    return client, sleeper

"""ChatClient against a real HTTP server on 127.0.0.1: retries, timeouts, Retry-After, errors in 200s."""

from __future__ import annotations

import email.utils
import random
import time
from datetime import datetime, timedelta, timezone

import numpy as np
import pytest

from llm_server import FAKE_KEY, Reply, ScriptedServer, chat, closed_port_url, llama_cpp_gate, make_client
from rl_sar.llm.client import (ChatClient, LLMConnectionError, LLMHTTPError, LLMResponseError,
                               LLMTimeoutError, parse_retry_after, rejects_response_format,
                               styled_response_format)
from rl_sar.llm.validation import STUCK_RESPONSE_SCHEMA, WAYPOINTS_RESPONSE_SCHEMA, response_format
from rl_sar.llm.config import LLMConfig

MESSAGES = [{"role": "user", "content": "Return ONLY JSON"}]


def test_success_sends_bearer_key_model_and_low_temperature():
    with ScriptedServer([chat('{"decision": "skip"}')]) as server:
        client, sleeper = make_client(server.base_url)
        result = client.chat(MESSAGES)
    assert result.text == '{"decision": "skip"}'
    assert [a.status for a in result.attempts] == [200]
    assert result.latency_s >= result.attempts[0].latency_s > 0
    assert sleeper.waits == []
    (seen,) = server.requests
    assert seen.path == "/v1/chat/completions"
    assert seen.headers["Authorization"] == f"Bearer {FAKE_KEY}"
    assert seen.body["model"] == "google/gemma-3-4b-it"
    assert seen.body["temperature"] == pytest.approx(0.1)
    assert seen.body["messages"] == MESSAGES
    assert "response_format" not in seen.body  # json_schema is off by default


def test_no_key_means_no_authorization_header():
    with ScriptedServer([chat("ok")]) as server:
        client, _ = make_client(server.base_url, key=None)
        client.chat(MESSAGES)
    assert "Authorization" not in server.requests[0].headers
    assert not client.has_api_key


def test_response_format_is_sent_only_when_configured():
    fmt = {"type": "json_schema", "json_schema": {"name": "x", "schema": {"type": "object"}, "strict": True}}
    with ScriptedServer([chat("a"), chat("b")]) as server:
        off, _ = make_client(server.base_url)
        on, _ = make_client(server.base_url, json_schema=True)
        off.chat(MESSAGES, fmt)
        on.chat(MESSAGES, fmt)
    assert "response_format" not in server.requests[0].body
    assert server.requests[1].body["response_format"] == fmt


def test_schema_style_json_object_sends_llama_cpp_form_which_it_accepts():
    with ScriptedServer([chat('{"waypoints": [[0, 5, 1.5]]}')], gate=llama_cpp_gate) as server:
        client, sleeper = make_client(server.base_url, json_schema=True, schema_style="json_object")
        result = client.chat(MESSAGES, response_format("segment"))
    assert result.text == '{"waypoints": [[0, 5, 1.5]]}'
    (seen,) = server.requests
    assert seen.body["response_format"] == {"type": "json_object", "schema": WAYPOINTS_RESPONSE_SCHEMA}
    assert result.request_body["response_format"] == seen.body["response_format"]  # what llm_calls.jsonl records
    assert sleeper.waits == []


def test_openai_form_refused_by_llama_cpp_with_500_is_not_retried():
    with ScriptedServer([chat("never sent")], gate=llama_cpp_gate) as server:
        client, sleeper = make_client(server.base_url, json_schema=True, max_attempts=4)
        with pytest.raises(LLMHTTPError, match=r"rejected response_format 'json_schema'.*json_object") as info:
            client.chat(MESSAGES, response_format("stuck"))
    assert info.value.status == 500
    assert len(server.requests) == 1 and len(info.value.attempts) == 1
    assert sleeper.waits == []
    assert server.requests[0].body["response_format"]["type"] == "json_schema"


def test_a_500_that_names_response_format_is_retried_when_none_was_sent():
    body = {"error": {"message": "validation error on response_format"}}
    with ScriptedServer([Reply(500, body), chat("ok")]) as server:
        client, sleeper = make_client(server.base_url, json_schema=False)
        result = client.chat(MESSAGES, response_format("stuck"))
    assert [a.status for a in result.attempts] == [500, 200]
    assert "response_format" not in server.requests[0].body


def test_styled_response_format_converts_between_the_two_forms():
    openai = response_format("stuck")
    llama = styled_response_format(openai, "json_object")
    assert llama == {"type": "json_object", "schema": STUCK_RESPONSE_SCHEMA}
    assert styled_response_format(openai, "json_schema") is openai
    # A form given explicitly (scripts/measure_local_llm.py sends llama.cpp's) goes out unchanged.
    assert styled_response_format(llama, "json_schema") is llama
    assert styled_response_format(llama, "json_object") is llama
    assert styled_response_format({"type": "text"}, "json_object") == {"type": "text"}
    with pytest.raises(ValueError, match="'grammar'"):
        styled_response_format(openai, "grammar")


@pytest.mark.parametrize("status, text, rejected", [
    (500, "{'loc': ('body', 'response_format', 'type'), 'type': 'literal_error'}", True),
    (400, '{"error": "response_format json_schema is not supported by this model"}', True),
    (500, '{"error": "CUDA out of memory"}', False),
    (503, '{"error": "invalid upstream response"}', False),
    (200, "response_format invalid", False),
])
def test_rejects_response_format(status, text, rejected):
    assert rejects_response_format(status, text) is rejected


def test_500_then_success_retries_with_jittered_exponential_backoff():
    with ScriptedServer([Reply(500, {"error": "boom"}), Reply(503, "busy"), chat("fine")]) as server:
        client, sleeper = make_client(server.base_url, backoff_base_s=0.2, backoff_max_s=10.0)
        result = client.chat(MESSAGES)
    assert result.text == "fine"
    assert [a.status for a in result.attempts] == [500, 503, 200]
    assert len(server.requests) == 3
    # Equal jitter: attempt k waits in [base 2^(k-1) / 2, base 2^(k-1)].
    assert 0.1 <= sleeper.waits[0] <= 0.2 and 0.2 <= sleeper.waits[1] <= 0.4
    assert [a.wait_s for a in result.attempts] == sleeper.waits + [0.0]


def test_jitter_is_reproducible_from_the_injected_rng():
    waits = []
    for rng in (np.random.default_rng(7), np.random.default_rng(7), random.Random(7)):
        with ScriptedServer([Reply(502), chat("x")]) as server:
            client, sleeper = make_client(server.base_url)
            client._rng = rng
            client.chat(MESSAGES)
        waits.append(sleeper.waits[0])
    assert waits[0] == waits[1]
    assert 0.05 <= waits[2] <= 0.1


def test_backoff_is_capped():
    with ScriptedServer([Reply(500)] * 4 + [chat("x")]) as server:
        client, sleeper = make_client(server.base_url, max_attempts=5, backoff_base_s=1.0, backoff_max_s=1.5)
        client.chat(MESSAGES)
    assert max(sleeper.waits) <= 1.5
    assert min(sleeper.waits[1:]) >= 0.75


def test_429_retry_after_seconds_is_honoured():
    with ScriptedServer([Reply(429, {"error": "slow down"}, {"Retry-After": "2"}), chat("ok")]) as server:
        client, sleeper = make_client(server.base_url)
        result = client.chat(MESSAGES)
    assert result.text == "ok"
    assert sleeper.waits == [2.0]
    assert [a.status for a in result.attempts] == [429, 200]


def test_retry_after_is_capped_by_config():
    with ScriptedServer([Reply(429, {}, {"Retry-After": "3600"}), chat("ok")]) as server:
        client, sleeper = make_client(server.base_url, retry_after_max_s=4.0)
        client.chat(MESSAGES)
    assert sleeper.waits == [4.0]


def test_retry_after_http_date():
    when = datetime.now(timezone.utc) + timedelta(seconds=3)
    header = email.utils.format_datetime(when, usegmt=True)
    with ScriptedServer([Reply(503, {}, {"Retry-After": header}), chat("ok")]) as server:
        client, sleeper = make_client(server.base_url)
        client.chat(MESSAGES)
    assert 1.0 <= sleeper.waits[0] <= 3.0


def test_parse_retry_after():
    now = datetime(2024, 1, 1, tzinfo=timezone.utc)
    assert parse_retry_after("5", now) == 5.0
    assert parse_retry_after(" 0.5 ", now) == 0.5
    assert parse_retry_after("-3", now) == 0.0
    assert parse_retry_after("Mon, 01 Jan 2024 00:00:10 GMT", now) == 10.0
    assert parse_retry_after("Sun, 31 Dec 2023 23:59:00 GMT", now) == 0.0  # in the past: go now
    assert parse_retry_after("soon", now) is None
    assert parse_retry_after(None, now) is None
    assert parse_retry_after("nan", now) is None


@pytest.mark.parametrize("status", [400, 401, 403, 404, 422])
def test_client_errors_are_never_retried(status):
    with ScriptedServer([Reply(status, {"error": {"message": "no"}}), chat("never sent")]) as server:
        client, sleeper = make_client(server.base_url)
        with pytest.raises(LLMHTTPError) as info:
            client.chat(MESSAGES)
    assert info.value.status == status
    assert len(server.requests) == 1 and sleeper.waits == []
    assert len(info.value.attempts) == 1 and info.value.attempts[0].status == status
    assert f"HTTP {status}" in str(info.value)


@pytest.mark.parametrize("status", [408, 429, 500, 502, 503, 504])
def test_retryable_statuses_exhaust_attempts(status):
    with ScriptedServer([Reply(status)] * 3) as server:
        client, sleeper = make_client(server.base_url, max_attempts=3)
        with pytest.raises(LLMHTTPError) as info:
            client.chat(MESSAGES)
    assert len(server.requests) == 3 and len(sleeper.waits) == 2
    assert [a.status for a in info.value.attempts] == [status] * 3
    assert "after 3 attempt(s)" in str(info.value)


def test_read_timeout_is_retried_then_raised():
    with ScriptedServer([Reply(200, {}, delay_s=1.0), Reply(200, {}, delay_s=1.0)]) as server:
        client, sleeper = make_client(server.base_url, read_timeout_s=0.3, max_attempts=2)
        t0 = time.perf_counter()
        with pytest.raises(LLMTimeoutError) as info:
            client.chat(MESSAGES)
        elapsed = time.perf_counter() - t0
    assert len(info.value.attempts) == 2 and len(sleeper.waits) == 1
    assert all(a.status is None and "ReadTimeout" in a.error for a in info.value.attempts)
    assert all(0.25 <= a.latency_s < 0.9 for a in info.value.attempts)
    assert elapsed < 1.5
    assert info.value.latency_s == pytest.approx(elapsed, abs=0.1)


def test_slow_reply_then_fast_reply_succeeds():
    with ScriptedServer([Reply(200, {}, delay_s=0.8), chat("late but ok")]) as server:
        client, _ = make_client(server.base_url, read_timeout_s=0.3)
        result = client.chat(MESSAGES)
    assert result.text == "late but ok"
    assert [a.status for a in result.attempts] == [None, 200]


def test_connection_refused():
    client, sleeper = make_client(closed_port_url(), max_attempts=3)
    with pytest.raises(LLMConnectionError) as info:
        client.chat(MESSAGES)
    assert len(info.value.attempts) == 3 and len(sleeper.waits) == 2
    assert all("ConnectError" in a.error for a in info.value.attempts)


def test_error_inside_a_200_body():
    body = {"error": {"code": 400, "message": "Provider returned error"}}
    with ScriptedServer([Reply(200, body), chat("unused")]) as server:
        client, _ = make_client(server.base_url)
        with pytest.raises(LLMResponseError, match="Provider returned error"):
            client.chat(MESSAGES)
    assert len(server.requests) == 1  # a 400-class error in the body is not retried


def test_retryable_error_inside_a_200_body_is_retried():
    body = {"error": {"code": 502, "message": "upstream down"}}
    with ScriptedServer([Reply(200, body), chat("recovered")]) as server:
        client, _ = make_client(server.base_url)
        assert client.chat(MESSAGES).text == "recovered"


@pytest.mark.parametrize("body, match", [
    ({"id": "x", "choices": []}, "no choices"),
    ({"id": "x"}, "no choices"),
    ({"choices": [{"message": {"role": "assistant", "content": None}}]}, "no content"),
    ({"choices": [{"message": {"role": "assistant", "content": "   "}, "finish_reason": "length"}]}, "no content"),
    ("<html>gateway</html>", "not JSON"),
    ([1, 2], "non-object"),
])
def test_unusable_200_bodies_are_errors(body, match):
    with ScriptedServer([Reply(200, body)]) as server:
        client, _ = make_client(server.base_url)
        with pytest.raises(LLMResponseError, match=match):
            client.chat(MESSAGES)


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="ftp://x"):
        LLMConfig(base_url="ftp://x")
    with pytest.raises(ValueError, match="-1"):
        LLMConfig(read_timeout_s=-1)
    with pytest.raises(ValueError, match="0"):
        LLMConfig(max_attempts=0)
    with pytest.raises(ValueError, match="3.5"):
        LLMConfig(temperature=3.5)


def test_chat_url():
    assert LLMConfig().chat_url == "https://openrouter.ai/api/v1/chat/completions"
    assert LLMConfig(base_url="http://127.0.0.1:8080/v1/").chat_url == "http://127.0.0.1:8080/v1/chat/completions"


def test_repr_hides_the_key():
    client = ChatClient(LLMConfig(api_key_env="K"), rng=random.Random(0), environ={"K": FAKE_KEY})
    assert FAKE_KEY not in repr(client) and "api_key=set" in repr(client)


def test_rng_is_required_and_checked():
    with pytest.raises(TypeError, match="None"):
        ChatClient(LLMConfig(), rng=None)


def test_a_body_that_fails_to_decode_is_not_retried():
    bad_gzip = Reply(200, b"\x00not gzip", {"Content-Encoding": "gzip"})
    with ScriptedServer([bad_gzip, chat("unused")]) as server:
        client, _ = make_client(server.base_url)
        with pytest.raises(LLMResponseError, match="DecodingError"):
            client.chat(MESSAGES)
    assert len(server.requests) == 1

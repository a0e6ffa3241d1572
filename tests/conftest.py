"""Shared fixtures. ``local_llm_server``: one real llama.cpp server for the session (the [local-llm] extra).

``RL_SAR_TEST_LOCAL_MODEL`` picks the model (default: ``DEFAULT_LOCAL_MODEL``); without the extra,
tests that use the fixture are skipped, naming what to install.
"""

from __future__ import annotations

import os

import pytest

from rl_sar.llm.local_models import DEFAULT_LOCAL_MODEL
from rl_sar.llm.local_server import LocalLLMServer, missing_extra_reason

TEST_LOCAL_MODEL = os.environ.get("RL_SAR_TEST_LOCAL_MODEL", DEFAULT_LOCAL_MODEL)


@pytest.fixture(scope="session")
def local_llm_server(tmp_path_factory):
    """A running LocalLLMServer for RL_SAR_TEST_LOCAL_MODEL, shared by the session; skips without the extra."""
    reason = missing_extra_reason(TEST_LOCAL_MODEL)
    if reason is not None:
        pytest.skip(reason)
    log_path = tmp_path_factory.mktemp("local_llm") / "server.log"
    with LocalLLMServer(TEST_LOCAL_MODEL, log_path=log_path) as server:
        yield server

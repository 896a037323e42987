"""The baselines' tests run in the clean LLM environment of tests/conftest.py (the loopback chat server there)."""

import pytest


@pytest.fixture(autouse=True)
def _clean_llm_env(llm_env):
    return llm_env

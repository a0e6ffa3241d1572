"""A small language model on this machine: process and packaging code, apart from the planner.

- ``rl_sar.llm.local.models``: finds GGUF models that PyPI packages ship (``importlib.resources``;
  nothing is downloaded at run time).
- ``rl_sar.llm.local.server``: runs llama.cpp's OpenAI-compatible server on 127.0.0.1 as a child
  process and stops it again; ``python -m rl_sar.llm.local.server`` serves one by hand.

The planner talks to that server like to any endpoint (``rl_sar.llm.client.ChatClient``); nothing
outside ``eval.py --planner local``, ``scripts/measure_local_llm.py`` and the tests imports this
package. Neither module needs ``llama_cpp`` to import: the ``[local-llm]`` extra runs as a separate
process, found with ``importlib.util.find_spec``.
"""

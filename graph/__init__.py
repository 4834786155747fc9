"""The LG-VLN agent: a LangGraph state graph whose nodes call ``rust_tools`` and perception backends.

``graph`` never imports ``evals``: environments and backends are handed to it at run time.
"""

from graph.config import AgentConfig

__all__ = ["AgentConfig"]

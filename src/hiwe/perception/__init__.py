"""Perception: pointers (image + instruction -> named image points) and the shared answer parsers."""

from hiwe.registry import Registry

POINTERS = Registry("pointer")
POINTERS.add("oracle", "hiwe.perception.oracle:OraclePointer")
POINTERS.add("lite", "hiwe.perception.lite.pointer:LitePointer")
POINTERS.add("qwen", "hiwe.perception.qwen:QwenPointer")
POINTERS.add("openai", "hiwe.perception.openai_api:OpenAIPointer")

__all__ = ["POINTERS"]

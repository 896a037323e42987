"""Perception: pointers (image + instruction -> named image points) and the shared answer parsers."""

from hiwe.registry import Registry

POINTERS = Registry("pointer")
POINTERS.add("oracle", "hiwe.perception.oracle:OraclePointer")

__all__ = ["POINTERS"]

"""Configuration plumbing: the command line and YAML files, both from the configuration dataclasses.

The flags come from `tyro <https://brentyi.github.io/tyro/>`_ (pinned in pyproject.toml): one flag per dataclass
field, dotted for nesting, the field's docstring as its help and its default shown once (``--planner.backend
openai --planner.openai.model deepseek-reasoner --hgm.use_rgb False``). tyro was chosen over draccus because it
passes a string flag through as the string typed (draccus reads every value as YAML, so ``--instruction yes``
would become ``True``), parses ``tuple[str, ...]`` fields as lists (``--tasks put_block push_block``), types
``Literal`` fields as choices and exposes its parse failures to a hook, which this module turns into one-line
errors naming the flag.

A YAML file (``--config run.yaml``) holds the same tree (``planner: {backend: openai, openai: {model: m}}``); it is
turned into the same flags, placed before the command line's, so flags override the file and the file is checked
by the same parser (an unknown key is an error naming it).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TypeVar

import yaml

from hiwe.errors import ConfigError

T = TypeVar("T")


def tree_to_args(tree: dict, prefix: str = "") -> list[str]:
    """Flags that say what the (nested) mapping ``tree`` says: ``{"hgm": {"use_rgb": False}}`` ->
    ``["--hgm.use_rgb=False"]``; a scalar is written ``--name=value`` (so a value starting with ``--`` stays a
    value), a list as several values, None as ``None`` (the string ``"None"`` reads as None too)."""
    if not isinstance(tree, dict):
        raise ConfigError(f"expected a mapping{f' at {prefix[:-1]!r}' if prefix else ''}, got {tree!r}")
    args: list[str] = []
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            args += tree_to_args(value, f"{name}.")
        elif isinstance(value, (list, tuple)):
            args += [f"--{name}", *(str(v) for v in value)]
        else:
            args.append(f"--{name}={value}")
    return args


def _one_line(event: Any) -> None:
    """tyro's parse-failure hook: raise a one-line ConfigError naming the flag (other events print tyro's box)."""
    from tyro import _errors as te  # tyro's documented hook (private module: tyro is pinned exactly)

    arg = getattr(event, "argument", None)
    flag = arg.display_name() if arg is not None else None
    if isinstance(event, te.InvalidChoice):
        choices = ", ".join(str(c) for c in (arg.lowered.choices or ()))
        raise ConfigError(f"{flag}: invalid choice {event.value!r}; valid: {choices}")
    if isinstance(event, te.InstantiationFailure):
        raise ConfigError(f"{flag}: {event.message}" if flag and not event.message.startswith("--") else event.message)
    if isinstance(event, te.UnrecognizedArgs):
        raise ConfigError(f"unrecognized arguments: {' '.join(event.tokens)} (--help lists the options)")
    if isinstance(event, te.BadValue):
        raise ConfigError(f"{flag}: a value is missing")
    if isinstance(event, te.MissingArgs):
        names = ", ".join(a.arg.display_name() for a in event.missing_arguments)
        raise ConfigError(f"missing required argument(s): {names} (--help lists the options)")


def parse(cls: type[T], args: Sequence[str], *, prog: str | None = None, description: str | None = None) -> T:
    """``cls`` from command-line ``args`` (``--config FILE`` first loads a YAML file of the same tree).

    Raises:
        ConfigError: a bad flag or value, an unknown option in the file, or a value out of its range (a
            one-line message naming the flag).
    """
    import tyro
    from tyro import _errors as te

    args = list(args)
    given = [i for i, a in enumerate(args) if a == "--config" or a.startswith("--config=")]
    if given:
        i = given[0]
        if args[i] == "--config":
            if i + 1 >= len(args):
                raise ConfigError("--config: give a YAML file")
            file, rest = args[i + 1], args[:i] + args[i + 2:]
        else:
            file, rest = args[i].partition("=")[2], args[:i] + args[i + 1:]
        path = Path(file)
        if not path.is_file():
            raise ConfigError(f"--config {path}: no such file")
        try:
            tree = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as e:
            raise ConfigError(f"--config {path}: not valid YAML ({' '.join(str(e).split())})") from None
        args = tree_to_args(tree) + rest
    with te.on_parse_error(_one_line):
        try:
            return tyro.cli(cls, args=args, prog=prog, description=description,
                            use_underscores=True, config=(tyro.conf.FlagConversionOff,))
        except ConfigError:
            raise
        except ValueError as e:  # a dataclass's own check outside tyro's hook
            raise ConfigError(str(e)) from None


def from_dict(cls: type[T], data: dict | None) -> T:
    """``cls`` from a (nested) mapping, through the same parser as the command line (unknown keys are errors)."""
    return parse(cls, tree_to_args(dict(data or {})))


def to_dict(obj: Any) -> dict:
    """A configuration dataclass as plain data (tuples as lists), for JSON results and YAML files."""

    def conv(v: Any) -> Any:
        if dataclasses.is_dataclass(v):
            return {f.name: conv(getattr(v, f.name)) for f in dataclasses.fields(v)}
        if isinstance(v, (tuple, list)):
            return [conv(x) for x in v]
        if isinstance(v, Path):
            return str(v)
        return v

    return conv(obj)


def with_options(config: T, options: dict[str, Any], *, what: str) -> T:
    """``config`` (a dataclass) with the fields in ``options`` replaced.

    Raises:
        ConfigError: an option that is not a field (the message lists the fields).
    """
    names = [f.name for f in dataclasses.fields(config)]  # type: ignore[arg-type]
    unknown = sorted(set(options) - set(names))
    if unknown:
        raise ConfigError(f"{what} has no option(s) {', '.join(unknown)}; its options are: {', '.join(names)}")
    return dataclasses.replace(config, **options) if options else config  # type: ignore[type-var]


def check_sections(stages: Sequence[Any], name: str) -> None:
    """Refuse a backend section set away from its defaults that no run selects (a forgotten ``--pointer.backend``
    must not run the default backend silently).

    Args:
        stages: the stage configs a command runs (one for ``hiwe run``; one per variant for ``hiwe eval``), each
            with a ``backend`` field and one dataclass field per built-in backend, named like it.
        name: the stage's flag prefix (``pointer``, ``planner``).

    Raises:
        ConfigError: naming the section's first changed option and the selected backend(s).
    """
    selected = {s.backend for s in stages}
    for stage in stages:
        for f in dataclasses.fields(stage):
            value = getattr(stage, f.name)
            if f.name in selected or not dataclasses.is_dataclass(value) or value == type(value)():
                continue
            changed = [g.name for g in dataclasses.fields(value) if getattr(value, g.name) != g.default]
            chosen = " / ".join(repr(b) for b in sorted(selected))
            raise ConfigError(f"--{name}.{f.name}.{changed[0] if changed else ''} is set, but --{name}.backend is "
                              f"{chosen}: set --{name}.backend {f.name} to use it")


def set_path(config: T, dotted: str, value: Any, *, what: str = "override") -> T:
    """``config`` with the field at ``dotted`` (``"hgm.use_rgb"``) set to ``value``; the nested dataclasses are
    rebuilt with :func:`dataclasses.replace`, so their checks run again.

    A stage option that is not a field of the stage config but of its selected backend's section
    (``planner.ablation`` with ``planner.backend = openai``) sets that section's field.

    Raises:
        ConfigError: no such option (the message names it and lists the options there).
    """
    head, _, rest = dotted.partition(".")
    names = [f.name for f in dataclasses.fields(config)]  # type: ignore[arg-type]
    if head not in names:
        section = getattr(config, "backend", None)
        if rest == "" and section in names:  # an option of the selected backend
            return set_path(config, f"{section}.{head}", value, what=what)
        raise ConfigError(f"{what} sets {dotted!r}, but there is no option {head!r} here (options: "
                          f"{', '.join(names)}); this needs a feature that is not available in this configuration")
    if not rest:
        return dataclasses.replace(config, **{head: tuple(value) if isinstance(value, list) else value})
    inner = getattr(config, head)
    if not dataclasses.is_dataclass(inner):
        raise ConfigError(f"{what} sets {dotted!r}, but {head!r} is not a section")
    return dataclasses.replace(config, **{head: set_path(inner, rest, value, what=what)})  # type: ignore[type-var]

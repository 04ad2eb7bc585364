"""Every public class says what each of its constructor arguments is (sb3-contrib's ``:param`` convention)."""

from __future__ import annotations

import dataclasses
import inspect
import re

import pytest

import envs
import sb3_adverse
from envs import UavGridConfig, UavGridEnv

PUBLIC_CLASSES = [
    getattr(module, name)
    for module in (envs, sb3_adverse)
    for name in module.__all__
    if inspect.isclass(getattr(module, name)) and getattr(module, name) is not UavGridConfig
]


def documented(cls: type) -> list[str]:
    return re.findall(r":(?:param|ivar) (\w+):", cls.__doc__ or "")


def arguments(cls: type) -> list[str]:
    kinds = (inspect.Parameter.VAR_POSITIONAL, inspect.Parameter.VAR_KEYWORD)
    return [name for name, p in inspect.signature(cls).parameters.items() if p.kind not in kinds]


@pytest.mark.parametrize("cls", PUBLIC_CLASSES, ids=lambda cls: cls.__name__)
def test_every_constructor_argument_has_a_param_line(cls: type) -> None:
    missing = [name for name in arguments(cls) if name not in documented(cls)]
    assert not missing, f"{cls.__name__}'s docstring has no :param line for {missing}"


def test_the_env_documents_exactly_the_config_fields() -> None:
    # UavGridEnv takes its config's fields as keyword arguments, so its :param lines are the config's documentation.
    fields = [f.name for f in dataclasses.fields(UavGridConfig) if f.init]
    assert documented(UavGridEnv) == [*fields, "render_mode"]
    assert "UavGridEnv" in UavGridConfig.__doc__


def test_a_missing_param_line_is_found() -> None:
    class Undocumented:
        """Takes ``a`` and ``b``.

        :param a: the first.
        """

        def __init__(self, a: int, b: int) -> None:
            pass

    assert [name for name in arguments(Undocumented) if name not in documented(Undocumented)] == ["b"]

"""The ``scarce`` Typer app, its error handling and shared option checks."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, TypeVar

import typer
from rich.console import Console

__all__ = ["app", "choice", "console", "friendly_errors"]

app = typer.Typer(
    name="scarce",
    help="Reinforcement learning from scarce experience (Peshkin & Shelton, ICML 2002).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
console = Console(stderr=True)
F = TypeVar("F", bound=Callable[..., Any])


def friendly_errors(func: F) -> F:
    """Turn the library's input errors into a one-line message and exit code 2.

    Those are ``ValueError`` (bad values, files that do not parse) and
    ``FileNotFoundError``; anything else — a ``TypeError`` included — is a bug
    and keeps its traceback.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except (ValueError, FileNotFoundError) as exc:
            console.print(f"[bold red]error:[/] {exc}", highlight=False)
            raise typer.Exit(code=2) from None

    return wrapper  # type: ignore[return-value]


@app.callback()
def main() -> None:
    """Reinforcement learning from scarce experience."""


def choice(name: str, value: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(allowed)}; got {value!r}")
    return value


def plan_trials(text: str) -> tuple[int, ...]:
    """``--model-plans``: comma-separated trial counts such as ``25,40,60``; ``none``: ()."""
    if text.strip().lower() in ("", "none"):
        return ()
    try:
        return tuple(int(part) for part in text.split(","))
    except ValueError:
        raise ValueError(
            f"--model-plans must be comma-separated trial counts such as 25,40,60 (or none), "
            f"got {text!r}"
        ) from None

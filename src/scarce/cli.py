"""The ``scarce`` command line."""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from typing import Any, TypeVar

import typer
from rich.console import Console
from rich.table import Table

import scarce
from scarce.envs import list_envs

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
    """Turn ValueError/TypeError/FileNotFoundError into a one-line message and exit code 2."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except (ValueError, TypeError, FileNotFoundError) as exc:
            console.print(f"[bold red]error:[/] {exc}", highlight=False)
            raise typer.Exit(code=2) from None

    return wrapper  # type: ignore[return-value]


@app.callback()
def main() -> None:
    """Reinforcement learning from scarce experience."""


@app.command("version")
def version() -> None:
    """Print the installed version."""
    typer.echo(scarce.__version__)


@app.command("envs")
@friendly_errors
def envs(
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of a table."),
) -> None:
    """List the built-in environments with their sizes."""
    rows = list_envs()
    if as_json:
        typer.echo(json.dumps([r._asdict() for r in rows], indent=2))
        return
    table = Table(title="built-in environments")
    table.add_column("name", no_wrap=True)
    for col in ("S", "A", "O", "horizon", "discount"):
        table.add_column(col, justify="right")
    table.add_column("description")
    for r in rows:
        table.add_row(
            r.name,
            str(r.n_states),
            str(r.n_actions),
            str(r.n_observations),
            str(r.horizon),
            f"{r.discount:g}",
            r.description,
        )
    Console().print(table)


if __name__ == "__main__":  # pragma: no cover
    app()

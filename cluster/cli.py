"""The `dexray` command line."""

import typer

app = typer.Typer(help="dexray: distributed sim-to-real robot learning on Ray.")


def main() -> None:
    app()

"""Command ``h4lo serve WORKSPACE [--listen 127.0.0.1:8080] [--token T]``."""
from __future__ import annotations

import secrets
from pathlib import Path

import click

from h4lo.errors import H4loError


@click.command()
@click.argument("workspace", type=click.Path(path_type=Path), default=Path("."))
@click.option("--listen", default="127.0.0.1:8080", show_default=True,
              help="HOST:PORT. An address other than loopback needs a token (made up when not given).")
@click.option("--token", help="The token every request must carry when listening beyond loopback.")
def serve(workspace: Path, listen: str, token: str | None) -> None:
    """Serve the survey workbench over WORKSPACE (a folder of sessions and models)."""
    import uvicorn

    from h4lo.serve.app import create_app
    from h4lo.serve.security import allowed_hosts, is_loopback, parse_listen

    host, port = parse_listen(listen)
    loopback = is_loopback(host)
    if token is not None and len(token) < 16:
        raise H4loError("--token: expected at least 16 characters")
    if not loopback and token is None:
        token = secrets.token_urlsafe(24)
    shown = f"[{host}]" if ":" in host else host
    app = create_app(workspace, token=token, require_token=not loopback, hosts=allowed_hosts(host, port))
    url = f"http://{shown}:{port}/" + (f"?token={token}" if not loopback else "")
    click.echo(f"h4lo workbench over {Path(workspace).resolve()} at {url}", err=True)
    try:
        uvicorn.run(app, host=host, port=port, log_level="warning", access_log=False)
    except OSError as exc:
        raise H4loError(f"--listen {listen}: cannot listen there ({exc.strerror or exc})") from None

"""Run the app under uvicorn (one web process; the solver runs in the worker processes)."""

from __future__ import annotations

import logging
import sys

from .locks import FileLock, LockBusy
from .settings import load_settings


def serve(host=None, port=None, data_dir=None, workers=None, **overrides) -> None:
    import uvicorn
    from pydantic import ValidationError

    from .app import create_app
    from .auth import TokensFileError

    try:
        settings = load_settings(host=host, port=port, data_dir=data_dir, workers=workers, **overrides)
    except ValidationError as exc:
        for e in exc.errors():
            name = "FPMFLOW_" + "_".join(str(p) for p in e["loc"]).upper()
            print(f"fpmflow serve: invalid setting {name}={e.get('input')!r}: {e['msg']}", file=sys.stderr)
        sys.exit(2)
    # The app takes this lock at start-up too; checking here first turns a second service on the
    # same data dir into one line instead of uvicorn's start-up traceback.
    lock = FileLock(settings.data_dir / "service.lock")
    try:
        lock.acquire().release()
    except LockBusy:
        print(f"fpmflow serve: another fpmflow service (pid {lock.holder_pid()}) is using {settings.data_dir}; "
              "stop it, or give this one another --data-dir", file=sys.stderr)
        sys.exit(2)
    level = "DEBUG" if settings.log_level == "trace" else settings.log_level.upper()
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    log = logging.getLogger("fpmflow.service")
    if settings.tokens_file is None:
        if not settings.binds_loopback and not settings.insecure_no_auth:
            print(f"fpmflow serve: refusing to listen on {settings.host} without authentication: give a tokens file "
                  "(--tokens FILE or FPMFLOW_TOKENS_FILE; lines '<owner> <token> [admin]'), or pass "
                  "--insecure-no-auth (FPMFLOW_INSECURE_NO_AUTH=1) if something else guards the network",
                  file=sys.stderr)
            sys.exit(2)
        log.warning("no tokens file: the service is open to anyone who can reach %s:%s (every request acts as "
                    "the admin owner 'anonymous')", settings.host, settings.port)
    try:
        app = create_app(settings)
    except TokensFileError as exc:
        print(f"fpmflow serve: {exc}", file=sys.stderr)
        sys.exit(2)
    if settings.tokens_file is not None:
        log.info("authentication: bearer tokens for %s from %s", ", ".join(sorted(app.state.tokens.owners)),
                 settings.tokens_file)
    config = uvicorn.Config(
        app, host=settings.host, port=settings.port, log_level=settings.log_level,
        access_log=settings.access_log, lifespan="on", timeout_graceful_shutdown=5,
        server_header=False, proxy_headers=False,
    )
    class Server(uvicorn.Server):
        def handle_exit(self, sig, frame):
            # Stop handing out jobs and interrupt running ones at once, while uvicorn
            # waits for open connections to close.
            hook = getattr(app.state, "on_exit_signal", None)
            if hook is not None:
                hook()
            super().handle_exit(sig, frame)

    server = Server(config)
    app.state.server = server
    server.run()
    if not server.started:
        sys.exit(3)

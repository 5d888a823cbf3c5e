"""``python -m service [--host H] [--port P] [--data-dir DIR] [--workers N] [--executor dask --scheduler ADDR]``."""

from __future__ import annotations

import argparse


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m service", description="Run the fpmflow job service.")
    p.add_argument("--host", help="address to listen on (FPMFLOW_HOST, default 127.0.0.1)")
    p.add_argument("--port", type=int, help="TCP port (FPMFLOW_PORT, default 8000)")
    p.add_argument("--data-dir", help="job store and results (FPMFLOW_DATA_DIR, default ./fpmflow-data)")
    p.add_argument("--workers", type=int, help="solver worker processes (FPMFLOW_WORKERS)")
    p.add_argument("--log-level", choices=["critical", "error", "warning", "info", "debug", "trace"])
    p.add_argument("--tokens", metavar="FILE", help="bearer tokens, '<owner> <token> [admin]' a line "
                                                    "(FPMFLOW_TOKENS_FILE)")
    p.add_argument("--insecure-no-auth", action="store_true",
                   help="allow a non-loopback --host without a tokens file (FPMFLOW_INSECURE_NO_AUTH)")
    p.add_argument("--allowed-hosts", metavar="NAMES", help="comma-separated Host names besides loopback "
                                                            "(FPMFLOW_ALLOWED_HOSTS)")
    p.add_argument("--executor", choices=["local", "dask"], help="FPMFLOW_EXECUTOR, default local")
    p.add_argument("--scheduler", help="Dask scheduler address for --executor dask (FPMFLOW_SCHEDULER)")
    a = p.parse_args(argv)
    from . import serve

    serve(host=a.host, port=a.port, data_dir=a.data_dir, workers=a.workers, log_level=a.log_level,
          tokens_file=a.tokens, insecure_no_auth=a.insecure_no_auth or None, allowed_hosts=a.allowed_hosts,
          executor=a.executor, scheduler=a.scheduler)


if __name__ == "__main__":
    main()

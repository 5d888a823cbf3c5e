"""fpmflow job service: a FastAPI + uvicorn REST service around :mod:`fpm_core`.

``serve()`` runs it; see ``docs/service.md``. Importing this package is cheap (worker
processes import it); the web stack is imported by ``serve``/``create_app`` only.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["serve", "create_app", "__version__"]


def serve(host: str | None = None, port: int | None = None, data_dir=None, workers: int | None = None,
          **settings) -> None:
    """Run the service in the foreground until SIGINT/SIGTERM.

    ``None`` means: from the ``FPMFLOW_*`` environment, else the default (127.0.0.1, 8000,
    ./fpmflow-data, cpu_count // 2 workers). Other settings (``max_particles``, ...) may be
    passed as keywords.
    """
    from .server import serve as _serve

    _serve(host=host, port=port, data_dir=data_dir, workers=workers, **settings)


def create_app(settings=None):
    from .app import create_app as _create_app

    return _create_app(settings)

"""Python client of the fpmflow job service (HTTP only: no solver, no Numba).

    from fpmflow_client import Client
    with Client("http://127.0.0.1:8000") as c:
        job = c.submit("poiseuille", {"re": 0.1, "resolution": 20})
        job = c.wait(job.id, progress=True)
        c.download(job.id, "out/")          # out/results.vtkhdf, out/results.pvd, out/frames/*.vtu
"""

__version__ = "0.1.0"

from .client import Artifact, Client, Job, JobPage  # noqa: E402
from .errors import (  # noqa: E402
    ApiError,
    BadRequest,
    Conflict,
    ConnectionFailed,
    FieldError,
    FpmflowError,
    IdempotencyKeyReused,
    JobCancelled,
    JobFailed,
    JobNotFinished,
    LimitExceeded,
    NotFound,
    PayloadTooLarge,
    ServerError,
    ServiceUnavailable,
    UnsupportedMediaType,
    ValidationFailed,
    WaitTimeout,
)

__all__ = [
    "ApiError", "Artifact", "BadRequest", "Client", "Conflict", "ConnectionFailed", "FieldError", "FpmflowError",
    "IdempotencyKeyReused", "Job", "JobCancelled", "JobFailed", "JobNotFinished", "JobPage", "LimitExceeded", "NotFound",
    "PayloadTooLarge", "ServerError", "ServiceUnavailable", "UnsupportedMediaType", "ValidationFailed",
    "WaitTimeout", "__version__",
]

"""Service settings: defaults, overridden by ``FPMFLOW_*`` environment variables, overridden
by explicit arguments to :func:`service.serve` / the command line.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


def _default_workers() -> int:
    return max(1, (os.cpu_count() or 2) // 2)


class Settings(BaseSettings):
    """Every field can be set as ``FPMFLOW_<FIELD NAME IN CAPITALS>``."""

    model_config = SettingsConfigDict(env_prefix="FPMFLOW_", extra="ignore", validate_default=True)

    host: str = Field("127.0.0.1", description="address to listen on")
    port: int = Field(8000, ge=0, le=65535, description="TCP port (0: any free port)")
    data_dir: Path = Field(Path("fpmflow-data"), description="job store (jobs.sqlite) and result files")
    workers: int = Field(default_factory=_default_workers, ge=0, le=256,
                         description="solver worker processes (0: accept jobs, run none)")

    # Limits on what one request may ask for (checked before a job is created).
    max_particles: int = Field(200_000, ge=1, description="fluid + wall particles of one case")
    max_steps: int = Field(2_000_000, ge=1, description="time steps of one case")
    max_frames: int = Field(2_000, ge=1, description="output frames of one case")
    max_body_bytes: int = Field(1_048_576, ge=1024, description="largest request body")
    max_queued: int = Field(10_000, ge=1, description="queued jobs beyond which submissions get 503")
    max_study_runs: int = Field(100, ge=1, description="runs (case x method x resolution) of one study job")
    max_study_particle_steps: int = Field(10_000_000_000, ge=1,
                                          description="sum over a study's runs of particles x time steps")

    # Execution.
    executor: Literal["local", "dask"] = Field(
        "local", description="'local': worker processes of this service; 'dask': tasks on a Dask cluster")
    scheduler: str | None = Field(None, description="the Dask scheduler's address (executor 'dask'), "
                                                    "e.g. tcp://10.0.0.5:8786")
    job_function: str = Field("service.jobs:run_case",
                              description="'module:function' a worker calls as f(spec, out_dir, progress)")
    study_function: str = Field("service.jobs:run_study",
                                description="'module:function' a worker calls for a study job as "
                                            "f(study_spec, out_dir, progress)")
    numba_threads: int | None = Field(None, ge=1, le=1024,
                                      description="NUMBA_NUM_THREADS of each worker (default: cores // workers)")
    progress_interval_s: float = Field(0.25, gt=0, le=60, description="least time between progress writes")
    poll_interval_s: float = Field(0.5, gt=0, le=60, description="idle worker poll for queued jobs")
    supervise_interval_s: float = Field(0.25, gt=0, le=60, description="worker liveness check period")
    cancel_grace_s: float = Field(30.0, gt=0, description="a cancelled job that has not stopped by then is killed")
    shutdown_grace_s: float = Field(10.0, ge=0, description="on shutdown, time running jobs get to stop")
    orphan_wait_s: float = Field(30.0, ge=0, description="on start, time to wait for workers of a dead service")
    max_attempts: int = Field(3, ge=1, le=100,
                              description="times a job is started: a job whose worker was lost, or that was running "
                                          "when the service stopped, continues from its checkpoint until then")

    log_level: str = Field("info", pattern=r"^(critical|error|warning|info|debug|trace)$")
    access_log: bool = True

    @model_validator(mode="after")
    def _scheduler_for_dask(self) -> "Settings":
        if self.executor == "dask" and not self.scheduler:
            raise ValueError("executor 'dask' needs the scheduler's address (--scheduler or FPMFLOW_SCHEDULER)")
        return self

    @field_validator("data_dir")
    @classmethod
    def _absolute(cls, v: Path) -> Path:
        return v.expanduser().resolve()

    @property
    def db_path(self) -> Path:
        return self.data_dir / "jobs.sqlite"

    @property
    def jobs_dir(self) -> Path:
        return self.data_dir / "jobs"

    @property
    def cache_dir(self) -> Path:
        return self.data_dir / "cache"


def load_settings(**overrides) -> Settings:
    """Settings from the environment, with the given non-``None`` values on top."""
    return Settings(**{k: v for k, v in overrides.items() if v is not None})

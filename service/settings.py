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

    # Who may use the service.
    tokens_file: Path | None = Field(None, description="'<owner> <token> [admin]' a line; without it the service "
                                                        "is open to anyone who can reach it (loopback only)")
    insecure_no_auth: bool = Field(False, description="allow binding a non-loopback address without a tokens file")
    allowed_hosts: str = Field("", description="comma-separated names the Host header may carry ('*' any, "
                                               "'*.example.org' a domain); loopback names and the bind address "
                                               "are always allowed")
    max_streams: int = Field(64, ge=1, description="open event streams, in total")
    max_streams_per_owner: int = Field(8, ge=1, description="open event streams of one owner")

    # Limits on what one request may ask for (checked before a job is created).
    max_particles: int = Field(200_000, ge=1, description="fluid + wall particles of one case")
    max_steps: int = Field(2_000_000, ge=1, description="time steps of one case")
    max_frames: int = Field(2_000, ge=1, description="output frames of one case")
    max_body_bytes: int = Field(1_048_576, ge=1024, description="largest request body")
    max_queued: int = Field(10_000, ge=1, description="queued jobs beyond which submissions get 503")
    max_queued_per_owner: int = Field(100, ge=1, description="queued jobs of one owner beyond which its "
                                                             "submissions get 429")
    max_running_per_owner: int = Field(0, ge=0, description="running jobs of one owner (0: any number; free "
                                                            "workers go first to the owner with fewest running)")
    max_particle_steps: int = Field(20_000_000_000, ge=1, description="particles x time steps of one case")
    max_wall_estimate_s: float = Field(6 * 3600.0, gt=0, description="estimated wall time of one job (case or "
                                                                     "study) beyond which it is refused")
    cost_per_particle_step_s: float = Field(1e-6, gt=0, description="wall seconds per particle-step the estimate "
                                                                    "assumes (one thread, a conservative mean)")
    max_output_bytes: int = Field(4 * 2**30, ge=1, description="estimated size of one job's result files")
    max_job_wall_s: float = Field(24 * 3600.0, gt=0, description="a running job that exceeds this wall time is "
                                                                 "stopped (failed: budget exceeded)")
    max_study_runs: int = Field(100, ge=1, description="runs (case x method x resolution) of one study job")
    max_study_particle_steps: int = Field(10_000_000_000, ge=1,
                                          description="sum over a study's runs of particles x time steps")

    # Disk space of the data dir (see service/disk.py).
    min_free_bytes: int = Field(256 * 2**20, ge=0,
                                description="free bytes in the data dir below which new jobs are refused (507) "
                                            "and idle workers take no queued job")
    reserve_bytes: int = Field(16 * 2**20, ge=0,
                               description="size of the ballast file kept in the data dir for the job store "
                                           "(released when the disk is full); running jobs stop as failed 'no "
                                           "space left on device' below this much free space (0: neither)")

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
    warm_up: bool = Field(True, description="each worker compiles (or loads from Numba's cache) the solver's "
                                            "kernels before it takes a job; /healthz says phase 'compiling' meanwhile")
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
    def _settings_fit_together(self) -> "Settings":
        if self.min_free_bytes < self.reserve_bytes:
            raise ValueError(f"min_free_bytes ({self.min_free_bytes}) must be at least reserve_bytes "
                             f"({self.reserve_bytes}): a job taken below the reserve would stop at once")
        if self.executor == "dask" and not self.scheduler:
            raise ValueError("executor 'dask' needs the scheduler's address (--scheduler or FPMFLOW_SCHEDULER)")
        return self

    @field_validator("data_dir")
    @classmethod
    def _absolute(cls, v: Path) -> Path:
        return v.expanduser().resolve()

    @property
    def hosts(self) -> tuple[str, ...]:
        """The names the Host header may carry."""
        names = ["localhost", "127.0.0.1", "::1"]
        if self.host not in ("0.0.0.0", "::", ""):
            names.append(self.host.lower())
        names += [n.strip().lower() for n in self.allowed_hosts.split(",") if n.strip()]
        return tuple(dict.fromkeys(names))

    @property
    def binds_loopback(self) -> bool:
        return self.host in ("127.0.0.1", "localhost", "::1") or self.host.startswith("127.")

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

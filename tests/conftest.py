import subprocess

import numpy as np
import pytest


@pytest.fixture
def rng():
    return np.random.default_rng(20051)


@pytest.fixture
def small_disk(tmp_path):
    """Factory: ``small_disk(mib)`` -> a directory on a tmpfs of that size (a disk that can fill up).

    Mounting needs root (or CAP_SYS_ADMIN); where it is not permitted the test is skipped.
    Every mount is lazily unmounted at teardown, even if a process still has files open there.
    """
    mounts = []

    def make(mib: int, name: str = "disk"):
        mount_point = tmp_path / name
        mount_point.mkdir()
        try:
            subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={mib}m,mode=0755", "tmpfs", str(mount_point)],
                           check=True, capture_output=True, text=True, timeout=30)
        except (OSError, subprocess.CalledProcessError) as exc:
            detail = getattr(exc, "stderr", "") or exc
            pytest.skip(f"cannot mount a tmpfs here (needs root or CAP_SYS_ADMIN): {str(detail).strip()}")
        mounts.append(mount_point)
        return mount_point

    yield make
    for mount_point in reversed(mounts):
        subprocess.run(["umount", "--lazy", str(mount_point)], check=False, capture_output=True, timeout=30)

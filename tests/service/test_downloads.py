"""A download that a DELETE overtakes: the file is opened when the request is checked
(service/downloads.py), so removing it before the response is sent changes nothing. A plain
Starlette FileResponse fails there (it opens the path only when sending)."""

from __future__ import annotations

import pytest
from starlette.applications import Starlette
from starlette.responses import FileResponse
from starlette.routing import Route
from starlette.testclient import TestClient

from service.downloads import OpenedFileResponse, open_regular

CONTENT = bytes(range(256)) * 4096  # 1 MiB


def _app(path, respond):
    def download(request):
        response = respond(path)
        path.unlink()  # the DELETE wins the race: the file is gone before a byte is sent
        return response

    return Starlette(routes=[Route("/f", download)])


def _opened(path):
    return OpenedFileResponse(open_regular(path), path, "application/octet-stream", "f.bin")


def test_an_opened_file_is_served_whole_after_its_path_is_removed(tmp_path):
    path = tmp_path / "results.vtkhdf"
    path.write_bytes(CONTENT)
    r = TestClient(_app(path, _opened)).get("/f")
    assert r.status_code == 200 and r.content == CONTENT
    assert r.headers["content-length"] == str(len(CONTENT))


def test_a_range_of_an_opened_file_is_served_after_its_path_is_removed(tmp_path):
    path = tmp_path / "results.vtkhdf"
    path.write_bytes(CONTENT)
    r = TestClient(_app(path, _opened)).get("/f", headers={"Range": "bytes=1000-1999"})
    assert r.status_code == 206 and r.content == CONTENT[1000:2000]


def test_the_plain_file_response_fails_in_the_same_race(tmp_path):
    """The control: what the service did before."""
    path = tmp_path / "results.vtkhdf"
    path.write_bytes(CONTENT)
    with pytest.raises(RuntimeError, match="does not exist"):
        TestClient(_app(path, lambda p: FileResponse(p))).get("/f")


def test_symlinks_and_directories_are_not_opened(tmp_path):
    (tmp_path / "real").write_bytes(b"x")
    (tmp_path / "link").symlink_to(tmp_path / "real")
    (tmp_path / "dir").mkdir()
    assert open_regular(tmp_path / "link") is None
    assert open_regular(tmp_path / "dir") is None
    assert open_regular(tmp_path / "missing") is None

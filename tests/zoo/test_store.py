"""ttczoo.zoo.store against a real HTTP server on loopback: downloads, verification, failures."""

from __future__ import annotations

import hashlib
import os
import socket
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from ttczoo.zoo.errors import ZooError
from ttczoo.zoo.store import fetch, is_offline, sha256_file, verify_file, zoo_cache_dir

BODY = b"ttczoo checkpoint bytes " * 4096  # ~96 KiB: several reads, still instant
BODY_SHA = hashlib.sha256(BODY).hexdigest()
ENTRY = "tiny-entry"


class _Files:
    """What the test server serves (path -> (bytes, mode)) and the paths it was asked for."""

    def __init__(self) -> None:
        self.files: dict[str, tuple[bytes, str]] = {}
        self.requests: list[str] = []
        self.release = threading.Event()  # lets a "hang" handler go at teardown
        self.port = 0

    def url(self, path: str) -> str:
        return f"http://127.0.0.1:{self.port}{path}"


def _handler(state: _Files) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        protocol_version = "HTTP/1.1"  # needed for the chunked response

        def log_message(self, *args):  # keep test output quiet
            pass

        def do_GET(self):
            state.requests.append(self.path)
            self.close_connection = True
            body, mode = state.files.get(self.path, (b"", "404"))
            if mode == "404":
                self.send_error(404, "Not Found")
            elif mode == "hang":
                state.release.wait(5)
            elif mode == "good":
                self._headers({"Content-Length": str(len(body))})
                self.wfile.write(body)
            elif mode == "truncated":
                # Promise the whole body, send its first half, hang up.
                self._headers({"Content-Length": str(len(body))})
                self.wfile.write(body[: len(body) // 2])
            elif mode == "truncated_chunked":
                # A chunk header promising more than follows makes http.client raise IncompleteRead.
                self._headers({"Transfer-Encoding": "chunked"})
                self.wfile.write(b"%x\r\n" % len(body) + body[: len(body) // 2])
            else:
                raise AssertionError(mode)
            self.wfile.flush()

        def _headers(self, headers: dict[str, str]) -> None:
            self.send_response(200)
            self.send_header("Connection", "close")
            for key, value in headers.items():
                self.send_header(key, value)
            self.end_headers()

    return Handler


@pytest.fixture
def server():
    state = _Files()
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), _handler(state))
    state.port = httpd.server_address[1]
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.05})
    thread.daemon = True
    thread.start()
    try:
        yield state
    finally:
        state.release.set()
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=5)


@pytest.fixture(autouse=True)
def home(tmp_path, monkeypatch) -> Path:
    """TTCZOO_HOME in tmp_path, online unless a test says otherwise; returns the zoo folder."""
    monkeypatch.setenv("TTCZOO_HOME", str(tmp_path / "home"))
    monkeypatch.delenv("TTCZOO_OFFLINE", raising=False)
    return tmp_path / "home" / "zoo"


@pytest.fixture
def dest(home) -> Path:
    return home / ENTRY / "model.safetensors"


def _left_in(folder: Path, keep: Path | None = None) -> list[Path]:
    """What is in ``folder`` besides ``keep``: a download leaves no ``.partial`` file (nor any
    other) behind."""
    return sorted(p for p in folder.iterdir() if p != keep) if folder.exists() else []


# ---------------------------------------------------------------- helpers


def test_zoo_cache_dir_is_under_home_and_not_created(home):
    assert zoo_cache_dir() == home
    assert not home.exists()


@pytest.mark.parametrize(
    "value, expected",
    [("1", True), ("true", True), ("YES", True), ("On", True), ("0", False), ("", False)],
)
def test_is_offline_reads_env(monkeypatch, value, expected):
    monkeypatch.setenv("TTCZOO_OFFLINE", value)
    assert is_offline() is expected


def test_is_offline_false_when_unset():
    assert is_offline() is False


def test_sha256_file_matches_hashlib_on_multi_mib_file(tmp_path):
    data = os.urandom(3 * (1 << 20) + 123)  # spans several 1 MiB chunks and a ragged tail
    path = tmp_path / "big.bin"
    path.write_bytes(data)
    assert sha256_file(path) == hashlib.sha256(data).hexdigest()


def test_verify_file_accepts_good_file(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(BODY)
    verify_file(path, BODY_SHA.upper(), entry=ENTRY, size=len(BODY))
    assert path.read_bytes() == BODY


def test_verify_file_hash_mismatch_names_both_hashes_and_keeps_file(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(b"not it")
    with pytest.raises(ZooError) as err:
        verify_file(path, BODY_SHA, entry=ENTRY)
    message = str(err.value)
    assert ENTRY in message and str(path) in message
    assert BODY_SHA in message and hashlib.sha256(b"not it").hexdigest() in message
    assert path.exists()


def test_verify_file_delete_bad_removes_file(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(b"not it")
    with pytest.raises(ZooError, match="deleted"):
        verify_file(path, BODY_SHA, entry=ENTRY, delete_bad=True)
    assert not path.exists()


def test_verify_file_size_mismatch_names_sizes(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(BODY)
    with pytest.raises(ZooError, match=f"expected {len(BODY) + 1} bytes, found {len(BODY)}"):
        verify_file(path, BODY_SHA, entry=ENTRY, size=len(BODY) + 1)


def test_verify_file_rejects_malformed_hash(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(BODY)
    with pytest.raises(ZooError, match="not a sha256"):
        verify_file(path, "abc123", entry=ENTRY)


# ---------------------------------------------------------------- fetch over HTTP


def test_fetch_downloads_verifies_and_leaves_no_part_files(server, dest):
    server.files["/m.bin"] = (BODY, "good")
    out = fetch(server.url("/m.bin"), dest, sha256=BODY_SHA, entry=ENTRY, size=len(BODY))
    assert out == dest
    assert dest.read_bytes() == BODY
    assert _left_in(dest.parent, keep=dest) == []
    assert server.requests == ["/m.bin"]


def test_fetch_existing_good_file_does_not_contact_server(server, dest):
    server.files["/m.bin"] = (BODY, "good")
    fetch(server.url("/m.bin"), dest, sha256=BODY_SHA, entry=ENTRY, progress=False)
    fetch(server.url("/m.bin"), dest, sha256=BODY_SHA, entry=ENTRY, progress=False)
    assert server.requests == ["/m.bin"]
    assert dest.read_bytes() == BODY


def test_fetch_replaces_bad_existing_file(server, dest):
    dest.parent.mkdir(parents=True)
    dest.write_bytes(b"stale half-written junk")
    server.files["/m.bin"] = (BODY, "good")
    fetch(server.url("/m.bin"), dest, sha256=BODY_SHA, entry=ENTRY, progress=False)
    assert dest.read_bytes() == BODY
    assert server.requests == ["/m.bin"]
    assert _left_in(dest.parent, keep=dest) == []


def test_fetch_hash_mismatch_deletes_download(server, dest):
    corrupt = BODY[:-1] + b"X"
    server.files["/m.bin"] = (corrupt, "good")
    with pytest.raises(ZooError) as err:
        fetch(server.url("/m.bin"), dest, sha256=BODY_SHA, entry=ENTRY, progress=False)
    message = str(err.value)
    assert message.startswith(f"zoo entry {ENTRY}: the file from {server.url('/m.bin')} is corrupt")
    assert BODY_SHA in message and hashlib.sha256(corrupt).hexdigest() in message
    assert "the file was deleted" in message
    assert not dest.exists()
    assert _left_in(dest.parent, keep=dest) == []


TRUNCATIONS = [
    # Content-Length promises the whole file, half of it comes, the server hangs up.
    pytest.param("truncated", id="content-length"),
    # A chunk header promising more than follows: http.client raises IncompleteRead.
    pytest.param("truncated_chunked", id="chunked"),
]


@pytest.mark.parametrize("mode", TRUNCATIONS)
def test_fetch_truncated_download_fails_and_leaves_nothing(server, dest, mode):
    server.files["/m.bin"] = (BODY, mode)
    url = server.url("/m.bin")
    with pytest.raises(ZooError) as err:
        fetch(url, dest, sha256=BODY_SHA, entry=ENTRY, size=len(BODY), progress=False)
    message = str(err.value)
    assert ENTRY in message and url in message
    assert not dest.exists()
    assert _left_in(dest.parent) == []


@pytest.mark.parametrize(
    "mode",
    [
        pytest.param("truncated", id="content-length"),
        pytest.param("truncated_chunked", id="chunked"),
    ],
)
def test_fetch_truncated_download_says_so(server, dest, mode):
    server.files["/m.bin"] = (BODY, mode)
    url = server.url("/m.bin")
    with pytest.raises(ZooError) as err:
        fetch(url, dest, sha256=BODY_SHA, entry=ENTRY, size=len(BODY), progress=False)
    message = str(err.value)
    assert message.startswith(f"truncated download of {ENTRY} from {url}"), message
    assert f"put it at {dest}" in message


def test_fetch_complete_body_of_another_size_blames_the_manifest(server, dest):
    """The server sent the whole file and its hash matches, but the manifest's size differs."""
    server.files["/m.bin"] = (BODY, "good")
    with pytest.raises(ZooError) as err:
        fetch(
            server.url("/m.bin"),
            dest,
            sha256=BODY_SHA,
            entry=ENTRY,
            size=len(BODY) + 100,
            progress=False,
        )
    message = str(err.value)
    assert f"expected {len(BODY) + 100} bytes, found {len(BODY)} bytes" in message
    assert "the manifest is wrong" in message
    assert not dest.exists()
    assert _left_in(dest.parent) == []


def test_fetch_http_404(server, dest):
    with pytest.raises(ZooError, match="HTTP 404") as err:  # the tmp path holds "404" too
        fetch(server.url("/missing.bin"), dest, sha256=BODY_SHA, entry=ENTRY, progress=False)
    assert f"could not download zoo entry {ENTRY} from {server.url('/missing.bin')}" in str(
        err.value
    )
    assert f"put it at {dest}" in str(err.value)
    assert server.requests == ["/missing.bin"]
    assert not dest.exists()
    assert _left_in(dest.parent, keep=dest) == []


def test_fetch_unreachable_server_fails_fast(dest):
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    url = f"http://127.0.0.1:{port}/m.bin"
    start = time.monotonic()
    with pytest.raises(ZooError) as err:
        fetch(url, dest, sha256=BODY_SHA, entry=ENTRY, progress=False, timeout_s=2.0)
    assert time.monotonic() - start < 3.0
    assert url in str(err.value) and f"put it at {dest}" in str(err.value)
    assert not dest.exists()


def test_fetch_stalled_server_times_out(server, dest):
    server.files["/m.bin"] = (BODY, "hang")
    start = time.monotonic()
    with pytest.raises(ZooError, match="timed out"):
        fetch(server.url("/m.bin"), dest, sha256=BODY_SHA, entry=ENTRY, timeout_s=0.3)
    assert time.monotonic() - start < 3.0
    assert not dest.exists()
    assert _left_in(dest.parent, keep=dest) == []


# ---------------------------------------------------------------- offline and local sources


def test_fetch_offline_never_touches_network(server, dest, monkeypatch):
    monkeypatch.setenv("TTCZOO_OFFLINE", "1")
    server.files["/m.bin"] = (BODY, "good")
    url = server.url("/m.bin")
    with pytest.raises(ZooError) as err:
        fetch(url, dest, sha256=BODY_SHA, entry=ENTRY, progress=False)
    message = str(err.value)
    assert "TTCZOO_OFFLINE" in message and f"entry {ENTRY}" in message
    assert f"download {url} and put it at {dest}" in message
    assert f"zoo get {ENTRY}" in message
    assert server.requests == []
    assert not dest.exists()


def test_fetch_offline_uses_verified_cached_file(server, dest, monkeypatch):
    dest.parent.mkdir(parents=True)
    dest.write_bytes(BODY)
    monkeypatch.setenv("TTCZOO_OFFLINE", "1")
    assert fetch(server.url("/m.bin"), dest, sha256=BODY_SHA, entry=ENTRY) == dest
    assert server.requests == []


@pytest.mark.parametrize("as_uri", [True, False], ids=["file-url", "plain-path"])
def test_fetch_local_source_works_offline(tmp_path, dest, monkeypatch, as_uri):
    monkeypatch.setenv("TTCZOO_OFFLINE", "1")
    source = tmp_path / "published" / "m.bin"
    source.parent.mkdir()
    source.write_bytes(BODY)
    url = source.as_uri() if as_uri else str(source)
    assert fetch(url, dest, sha256=BODY_SHA, entry=ENTRY, size=len(BODY)) == dest
    assert dest.read_bytes() == BODY
    assert _left_in(dest.parent, keep=dest) == []


def test_fetch_local_source_hash_mismatch(tmp_path, dest):
    source = tmp_path / "m.bin"
    source.write_bytes(b"something else")
    with pytest.raises(ZooError, match="deleted"):
        fetch(source.as_uri(), dest, sha256=BODY_SHA, entry=ENTRY)
    assert not dest.exists()
    assert _left_in(dest.parent, keep=dest) == []


def test_fetch_missing_local_source(tmp_path, dest):
    with pytest.raises(ZooError, match="does not exist"):
        fetch(str(tmp_path / "nope.bin"), dest, sha256=BODY_SHA, entry=ENTRY)
    assert not dest.exists()


def test_fetch_unsupported_scheme(dest):
    with pytest.raises(ZooError, match="unsupported URL"):
        fetch("ftp://example.invalid/m.bin", dest, sha256=BODY_SHA, entry=ENTRY)

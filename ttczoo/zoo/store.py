"""Fetching and verifying zoo files on disk.

Zoo files live under ``$TTCZOO_HOME/zoo/<entry name>/<file name>`` (``TTCZOO_HOME`` defaults to
``~/.cache/ttczoo``). This module does not build those paths itself: the caller passes ``dest``,
and :func:`zoo_cache_dir` gives the root.

A file at ``dest`` is always complete and verified: downloads (``torch.hub``'s) go to a
temporary file in the same folder and are renamed onto ``dest`` only once the size and sha256
match. Set ``TTCZOO_OFFLINE=1`` to forbid network
access; ``file://`` URLs and local paths still work then.
"""

from __future__ import annotations

import contextlib
import hashlib
import http.client
import logging
import os
import re
import socket
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Iterator
from pathlib import Path

from ttczoo.cache import ttczoo_home
from ttczoo.zoo.errors import ZooError

__all__ = ["fetch", "is_offline", "sha256_file", "verify_file", "zoo_cache_dir"]

log = logging.getLogger(__name__)

_CHUNK = 1 << 20  # 1 MiB
_SHA256_RE = re.compile(r"[0-9a-f]{64}")
_TRUE = {"1", "true", "yes", "on"}


def zoo_cache_dir() -> Path:
    """The zoo's cache root, ``$TTCZOO_HOME/zoo``; not created here."""
    return ttczoo_home() / "zoo"


def sha256_file(path: str | os.PathLike) -> str:
    """The hex sha256 of a file, read in 1 MiB chunks so large checkpoints never sit in memory."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def is_offline() -> bool:
    """Whether ``TTCZOO_OFFLINE`` is set to 1, true, yes or on (any case)."""
    return os.environ.get("TTCZOO_OFFLINE", "").strip().lower() in _TRUE


def normal_sha256(value: object) -> str | None:
    """``value`` as a lower-case sha256 hex digest, or None when it is not one."""
    if not isinstance(value, str):
        return None
    digest = value.strip().lower()
    return digest if _SHA256_RE.fullmatch(digest) else None


def _expected_sha256(sha256: str, entry: str) -> str:
    """The expected digest in lower case; a malformed one is a manifest bug, said up front."""
    value = normal_sha256(sha256)
    if value is None:
        raise ZooError(
            f"zoo entry {entry}: {sha256!r} is not a sha256 (64 hex digits); fix the manifest"
        )
    return value


def verify_file(
    path: str | os.PathLike,
    sha256: str,
    *,
    entry: str,
    size: int | None = None,
    delete_bad: bool = False,
) -> None:
    """Check that a file has the expected size and sha256.

    Args:
        path: the file to check.
        sha256: expected hex digest.
        entry: zoo entry name, for the message.
        size: expected size in bytes; checked first, since it is free.
        delete_bad: remove the file when it does not match.

    Raises:
        ZooError: the file is missing, or its size or hash differ; the message names the entry,
            the file, and the expected and found values.
    """
    path = Path(path)
    expected = _expected_sha256(sha256, entry)
    if not path.is_file():
        raise ZooError(f"zoo entry {entry}: {path} does not exist")
    problem = None
    found_size = path.stat().st_size
    if size is not None and found_size != size:
        problem = f"expected {size} bytes, found {found_size} bytes"
    else:
        found = sha256_file(path)
        if found != expected:
            problem = f"expected sha256 {expected}, found {found}"
    if problem is None:
        return
    if delete_bad:
        path.unlink(missing_ok=True)
        action = "it was deleted; fetch it again"
    else:
        action = "delete it and fetch it again"
    raise ZooError(f"zoo entry {entry}: {path} is not the published file ({problem}); {action}")


def _local_source(url: str) -> Path | None:
    """The local path a ``file://`` URL or plain path names; None for http(s)."""
    parsed = urllib.parse.urlparse(url)
    scheme = parsed.scheme.lower()
    if scheme in ("http", "https"):
        return None
    if scheme == "file":
        return Path(urllib.request.url2pathname(parsed.path))
    # One letter is a Windows drive ("C:\\..."), not a scheme.
    if scheme == "" or len(scheme) == 1:
        return Path(url).expanduser()
    raise ZooError(f"unsupported URL {url}: use http://, https://, file:// or a local path")


def _get_by_hand(url: str, dest: Path) -> str:
    return f"download {url} and put it at {dest}"


@contextlib.contextmanager
def _socket_timeout(seconds: float) -> Iterator[None]:
    """A default socket timeout for the block: torch.hub's download takes none of its own."""
    old = socket.getdefaulttimeout()
    socket.setdefaulttimeout(seconds)
    try:
        yield
    finally:
        socket.setdefaulttimeout(old)


def fetch(
    url: str,
    dest: str | os.PathLike,
    *,
    sha256: str,
    entry: str,
    size: int | None = None,
    progress: bool = True,
    timeout_s: float = 30.0,
) -> Path:
    """Make ``dest`` hold the verified file from ``url``, downloading it only when needed.

    The download is ``torch.hub.download_url_to_file`` into a temporary file in ``dest``'s
    folder, renamed onto ``dest`` only when its size and sha256 match.

    Args:
        url: ``http://``, ``https://``, ``file://`` URL or a local path.
        dest: where the file goes, normally ``zoo_cache_dir() / entry / file name``; its folder
            is created as needed.
        sha256: expected hex digest of the file.
        entry: zoo entry name, for messages.
        size: expected size in bytes, if the manifest knows it.
        progress: show a progress bar while downloading.
        timeout_s: socket timeout for connecting and for each read, so a dead server fails
            instead of hanging.

    Returns:
        ``dest``, verified. A ``dest`` that already verifies is returned without any network
        access; one that does not is deleted and fetched again.

    Raises:
        ZooError: offline with no usable file, network or HTTP error, truncated download or
            hash mismatch. Nothing is left at ``dest`` and no temporary file remains.
    """
    from torch.hub import download_url_to_file

    dest = Path(dest)
    expected = _expected_sha256(sha256, entry)
    if dest.is_file():
        try:
            verify_file(dest, expected, entry=entry, size=size, delete_bad=True)
            return dest
        except ZooError as err:
            log.warning("%s. Fetching it again from %s", err, url)

    source = _local_source(url)
    if source is None and is_offline():
        raise ZooError(
            f"zoo entry {entry} is not in the cache and TTCZOO_OFFLINE is set, so it was not "
            f"downloaded; {_get_by_hand(url, dest)}, or run `python -m ttczoo zoo get {entry}` "
            "once online"
        )
    if source is not None and not source.is_file():
        raise ZooError(f"zoo entry {entry}: {source} does not exist; {_get_by_hand(url, dest)}")
    dest.parent.mkdir(parents=True, exist_ok=True)
    address = source.resolve().as_uri() if source is not None else url
    # torch.hub writes <tmp>.<hex>.partial and renames it to <tmp> when the body ends; the size
    # and hash are checked on <tmp>, so a short body is named as such and dest only ever holds
    # a verified file.
    tmp = dest.with_name(f"{dest.name}.{os.getpid()}.download")
    try:
        try:
            with _socket_timeout(timeout_s):
                download_url_to_file(address, str(tmp), progress=progress)
        except http.client.IncompleteRead as err:
            raise ZooError(
                f"truncated download of {entry} from {url} (the body broke off); try again, or "
                f"{_get_by_hand(url, dest)}"
            ) from err
        except urllib.error.HTTPError as err:
            err.close()
            raise _network_error(entry, url, dest, f"HTTP {err.code} {err.reason}") from err
        except urllib.error.URLError as err:
            raise _network_error(entry, url, dest, str(err.reason)) from err
        except (TimeoutError, ConnectionError, http.client.HTTPException) as err:
            raise _network_error(entry, url, dest, str(err) or type(err).__name__) from err
        received = tmp.stat().st_size
        found = sha256_file(tmp)
        if found == expected and size is not None and received != size:
            raise ZooError(
                f"zoo entry {entry}: {url} holds the right file (sha256 {found}) but the manifest "
                f"says its size is wrong (expected {size} bytes, found {received} bytes); the "
                "file was deleted; the manifest is wrong"
            )
        if found != expected and size is not None and received < size:
            raise ZooError(
                f"truncated download of {entry} from {url}: got {received} of {size} bytes; try "
                f"again, or {_get_by_hand(url, dest)}"
            )
        if found != expected:
            raise ZooError(
                f"zoo entry {entry}: the file from {url} is corrupt (expected sha256 {expected}, "
                f"found {found}, {received} bytes); the file was deleted. Try again; if it "
                "persists, the published file or the manifest is wrong"
            )
        os.replace(tmp, dest)
    finally:
        tmp.unlink(missing_ok=True)
        for partial in dest.parent.glob(f"{tmp.name}.*.partial"):  # torch.hub's, if it died
            partial.unlink(missing_ok=True)
    return dest


def _network_error(entry: str, url: str, dest: Path, reason: str) -> ZooError:
    return ZooError(
        f"could not download zoo entry {entry} from {url}: {reason}; check the network and try "
        f"again, or {_get_by_hand(url, dest)}"
    )

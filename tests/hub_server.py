"""A local stand-in for the Hugging Face Hub HTTP API, serving one dataset repository.

It answers the requests ``huggingface_hub`` (2.x) makes for ``snapshot_download(repo_id,
repo_type="dataset")``, read from its source:

* ``GET /api/datasets/{repo}/revision/{rev}``: repository info (``sha``, ``siblings``);
* ``GET /api/datasets/{repo}/tree/{rev}[/{path}]?recursive=...``: the file listing (one
  page; no ``Link: next`` header);
* ``HEAD /datasets/{repo}/resolve/{rev}/{file}``: ``X-Repo-Commit``, ``ETag`` and
  ``Content-Length`` (the metadata call of ``hf_hub_download``);
* ``GET`` of the same URL: the bytes, or ``206 Partial Content`` for ``Range: bytes=N-``.

Faults for tests: ``truncate`` maps files to a byte count: their first ``GET`` sends that
many of the declared bytes and drops the connection; a ``GET`` of a file in ``unavailable``
is answered ``503`` (after its cut, if it has one), so a cut transfer cannot be completed
until the test allows it. Every request is recorded (method, path, Range header). Binds 127.0.0.1 only.
"""

from __future__ import annotations

import hashlib
import json
import threading
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit

COMMIT = "0123456789abcdef0123456789abcdef01234567"


@dataclass
class HubState:
    """What the server serves and what it has seen."""

    repo_id: str
    files: dict[str, bytes]
    truncate: dict[str, int] = field(default_factory=dict)
    unavailable: set[str] = field(default_factory=set)
    requests: list[tuple[str, str, str | None]] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def requested(self, method: str) -> list[str]:
        """Repository file paths requested with ``method`` (HEAD or GET) on resolve URLs."""
        prefix = f"/datasets/{self.repo_id}/resolve/{COMMIT}/"
        return [
            p.removeprefix(prefix)
            for m, p, _ in self.requests
            if m == method and p.startswith(prefix)
        ]


def _oid(content: bytes) -> str:
    return hashlib.sha1(b"blob %d\0" % len(content) + content).hexdigest()  # git blob id


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    state: HubState  # set on the subclass made per server

    def log_message(self, format: str, *args: object) -> None:  # quiet test output
        pass

    def _send_json(self, document: object) -> None:
        body = json.dumps(document).encode()
        self.send_response(200)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def _not_found(self) -> None:
        body = b'{"error": "Entry not found"}'
        self.send_response(404)
        self.send_header("X-Error-Code", "EntryNotFound")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def _route(self) -> tuple[str, str] | None:
        path = unquote(urlsplit(self.path).path)
        repo = self.state.repo_id
        api = f"/api/datasets/{repo}"
        if path in (f"{api}/revision/main", f"{api}/revision/{COMMIT}", api):
            return "info", ""
        for rev in ("main", COMMIT):
            if path == f"{api}/tree/{rev}" or path.startswith(f"{api}/tree/{rev}/"):
                return "tree", path.removeprefix(f"{api}/tree/{rev}").strip("/")
            prefix = f"/datasets/{repo}/resolve/{rev}/"
            if path.startswith(prefix):
                return "file", path.removeprefix(prefix)
        return None

    def _record(self) -> None:
        with self.state.lock:
            self.state.requests.append(
                (self.command, unquote(urlsplit(self.path).path), self.headers.get("Range"))
            )

    def do_HEAD(self) -> None:
        self._record()
        route = self._route()
        if route is None or route[0] != "file" or route[1] not in self.state.files:
            self._not_found()
            return
        content = self.state.files[route[1]]
        self.send_response(200)
        self.send_header("X-Repo-Commit", COMMIT)
        self.send_header("ETag", f'"{_oid(content)}"')
        self.send_header("Content-Length", str(len(content)))
        self.send_header("Accept-Ranges", "bytes")
        self.end_headers()

    def do_GET(self) -> None:
        self._record()
        route = self._route()
        if route is None:
            self._not_found()
        elif route[0] == "info":
            siblings = [{"rfilename": name} for name in sorted(self.state.files)]
            self._send_json({"id": self.state.repo_id, "sha": COMMIT, "siblings": siblings,
                             "private": False})  # fmt: skip
        elif route[0] == "tree":
            entries = [
                {"type": "file", "path": name, "size": len(body), "oid": _oid(body)}
                for name, body in sorted(self.state.files.items())
                if name.startswith(route[1])
            ]
            self._send_json(entries)
        elif route[1] not in self.state.files:
            self._not_found()
        else:
            self._send_file(route[1])

    def _send_file(self, name: str) -> None:
        content = self.state.files[name]
        requested = self.headers.get("Range")
        if name in self.state.unavailable and name not in self.state.truncate:
            body = b"temporarily unavailable"
            self.send_response(503)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)
            return
        start = int(requested.removeprefix("bytes=").split("-")[0]) if requested else 0
        self.send_response(206 if requested else 200)
        self.send_header("X-Repo-Commit", COMMIT)
        self.send_header("ETag", f'"{_oid(content)}"')
        self.send_header("Content-Length", str(len(content) - start))
        if requested:
            self.send_header("Content-Range", f"bytes {start}-{len(content) - 1}/{len(content)}")
        self.end_headers()
        with self.state.lock:
            cut = None if requested else self.state.truncate.pop(name, None)
        if cut is not None:  # some bytes, then the connection drops
            self.wfile.write(content[:cut])
            self.wfile.flush()
            self.close_connection = True
            self.connection.shutdown(2)
            return
        self.wfile.write(content[start:])


class HubServer:
    """``with HubServer(state) as url:`` serves ``state`` at ``url`` (127.0.0.1, free port)."""

    def __init__(self, state: HubState) -> None:
        handler = type("Handler", (_Handler,), {"state": state})
        self.server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
        self.server.daemon_threads = True
        self.thread = threading.Thread(target=self.server.serve_forever, daemon=True)

    @property
    def url(self) -> str:
        host, port = self.server.server_address[:2]
        return f"http://{host}:{port}"

    def __enter__(self) -> str:
        self.thread.start()
        return self.url

    def __exit__(self, *exc: object) -> None:
        self.server.shutdown()
        self.server.server_close()
        self.thread.join(timeout=10)


def repo_files(dataset_root: Path, *, extra: dict[str, bytes] | None = None) -> dict[str, bytes]:
    """Every file under ``dataset_root`` keyed by its repository path, plus ``extra``."""
    files = {
        p.relative_to(dataset_root).as_posix(): p.read_bytes()
        for p in sorted(dataset_root.rglob("*"))
        if p.is_file()
    }
    return files | dict(extra or {})

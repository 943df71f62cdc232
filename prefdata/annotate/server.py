"""``prefdata annotate``: a local web page on which a person answers a dataset's queries.

Every URL carries a random token (``/a/TOKEN/...``); a request without it gets 403. The page shows
the two segments of the current query as clips side by side, played in step by the page from frame
strips the clip worker renders ahead. With ``swap_sides`` the page shows about half the queries the other way round and
the server turns the answer back, so the log always speaks of the first and second segment. An
answer is POSTed with the query it answers, so a key
pressed twice can never land on the next query (409), and it is on disk (``answers.AnswerLog``)
before the reply comes back. Reloading the page, or restarting the server, resumes at the first
query this annotator has not answered.
"""

from __future__ import annotations

import errno
import hashlib
import hmac
import ipaddress
import logging
import secrets
import signal
import socket
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from prefdata.annotate.answers import ANSWERS, AnswerLog, annotation_dir, queries_fingerprint
from prefdata.annotate.clips import ClipWorker
from prefdata.annotate.config import AnnotateConfig
from prefdata.annotate.queries import dataset_queries
from prefdata.annotate.render import scene_for
from prefdata.common.errors import PrefDataError
from prefdata.format import PreferenceDataset

if TYPE_CHECKING:
    from flask import Flask


def parse_subset(subset: str | None, n_queries: int) -> list[int]:
    """Query ids one annotator labels, in order: all of them, or those of share K of N."""
    if subset is None:
        return list(range(n_queries))
    k, sep, n = subset.partition("/")
    try:
        k_i, n_i = int(k), int(n)
    except ValueError:
        k_i = n_i = 0
    if not sep or not 1 <= k_i <= n_i:
        raise PrefDataError(f"subset must be K/N with 1 <= K <= N, got {subset!r}")
    return [q for q in range(n_queries) if q % n_i == k_i - 1]


class AnnotationSession:
    """One annotator's work on one dataset: queries, answers on disk, clips being rendered."""

    def __init__(self, config: AnnotateConfig):
        self.config = config
        # Absolute from the start: the web framework resolves a relative file path against its own
        # package folder, not the working directory the command was started in.
        self.dataset_path = Path(config.dataset).resolve()
        with PreferenceDataset(self.dataset_path) as ds:
            self.queries = dataset_queries(ds)
            pool = ds.pool
            if pool.physics is None:
                raise PrefDataError(
                    f"{self.dataset_path} has no physics state in its pool (/pool/physics), so its segments cannot "
                    f"be rendered for people (env {ds.attrs.get('env')!r}). Make the dataset with a simulator env "
                    "(e.g. `prefdata pairs --env walker`), whose rollouts record qpos/qvel per step")
            self.scene = scene_for(pool.physics_layout, pool.physics.shape[1])
            steps = ds.segment_steps(np.arange(len(ds.segment_index[0])))
            seeds = pool.source_seed[ds.segment_index[0]]
            self.fingerprint = queries_fingerprint(self.queries, *ds.segment_index, ds.segment_length)
            self.segment_length = ds.segment_length
            self.env = str(ds.attrs.get("env"))
        if len(self.queries) == 0:
            raise PrefDataError(f"{self.dataset_path} has no queries to label")
        self.order = parse_subset(config.subset, len(self.queries))
        self.in_order = set(self.order)
        self.folder = annotation_dir(self.dataset_path)
        self.worker = ClipWorker(self.scene, pool.physics, steps, seeds, self.folder / "clips", config.width,
                                 config.height)
        self.log: AnswerLog | None = None
        self._lock = threading.RLock()

    def open(self) -> None:
        """Open (create) the answer log and start rendering; the first writes of the session."""
        self.log = AnswerLog(self.folder / f"{self.config.annotator}.jsonl", self.config.annotator,
                             len(self.queries), self.fingerprint, dataset=self.dataset_path.name)
        self.worker.start()
        self._plan()

    def close(self) -> None:
        self.worker.stop()
        if self.log is not None:
            self.log.close()

    # -- what the page sees
    @property
    def answers(self) -> AnswerLog:
        """The annotator's answer log, once ``open`` has opened it."""
        if self.log is None:
            raise PrefDataError("the annotation session is not open")
        return self.log

    def _pending(self) -> list[int]:
        return [q for q in self.order if q not in self.answers.current]

    def _plan(self) -> None:
        ahead = self._pending()[: self.config.ahead + 1]
        self.worker.plan([int(s) for q in ahead for s in self.queries[q][::-1 if self.swapped(q) else 1]])

    def state(self) -> dict:
        with self._lock:
            return self._state()

    def swapped(self, query: int) -> bool:
        """Whether this annotator sees the query's second segment on the left."""
        if not self.config.swap_sides:
            return False
        digest = hashlib.sha256(f"{self.config.annotator}\0{query}".encode()).digest()
        return bool(digest[0] & 1)

    def _screen(self, query: int, answer: str) -> str:
        """A segment answer as the page shows it, or a page answer as stored: the same swap both ways."""
        if self.swapped(query) and answer in ("left", "right"):
            return "right" if answer == "left" else "left"
        return answer

    def _state(self) -> dict:
        log = self.answers
        pending = self._pending()
        current = pending[0] if pending else None
        answered = [a for q, a in log.current.items() if q in self.in_order]
        last = log.current[log.order[-1]] if log.order else None
        token = self.config.token
        return {
            "annotator": log.annotator, "dataset": self.dataset_path.name, "env": self.env,
            "total": len(self.order), "answered": len(answered),
            "skipped": sum(a.answer == "skip" for a in answered),
            "query": current, "done": current is None,
            "position": None if current is None else self.order.index(current),
            "next": pending[1:3],
            "frames": self.segment_length, "fps": self.config.fps,
            "width": self.config.width, "height": self.config.height,
            "can_undo": bool(log.order),
            "last": None if last is None else {"query": last.query, "answer": self._screen(last.query, last.answer)},
            "clip_url": f"/a/{token}/clip/",
        }

    def answer(self, query: object, answer: object) -> dict:
        """Record an answer from the page (``query`` and ``answer`` as the JSON body gave them)."""
        if not isinstance(query, int) or isinstance(query, bool):
            raise RequestError(400, "query must be a whole number")
        if answer not in ANSWERS:
            raise RequestError(400, f"answer must be one of {', '.join(ANSWERS)}")
        if query not in self.in_order:
            raise RequestError(404, f"query {query} does not exist for this annotator")
        with self._lock:
            if query in self.answers.current:
                raise RequestError(409, f"query {query} is already answered; undo it first to change the answer")
            self.answers.answer(query, self._screen(query, str(answer)), tuple(self.queries[query]),
                            swapped=self.swapped(query))
            self._plan()
            return self.state()

    def undo(self) -> dict:
        with self._lock:
            if not self.answers.order:
                raise RequestError(409, "nothing to undo")
            self.answers.undo()
            self._plan()
            return self.state()

    def clip(self, query: int, side: str) -> Path:
        if query < 0 or query >= len(self.queries) or side not in ("left", "right"):
            raise RequestError(404, "no such clip")
        first_on_screen = (side == "left") != self.swapped(query)
        return self.worker.clip(int(self.queries[query][0 if first_on_screen else 1]))


class RequestError(Exception):
    """A bad request from the page: an HTTP status and a message."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


def create_app(session: AnnotationSession) -> Flask:  # noqa: C901 (the page's routes are closures over one app's state)
    """The Flask app serving one session under /a/<token>/."""
    from flask import Flask, abort, jsonify, render_template, request, send_file

    app = Flask(__name__, template_folder=str(Path(__file__).parent / "templates"))
    token = session.config.token

    @app.before_request
    def check_token():
        given = (request.view_args or {}).get("token", "")
        if not hmac.compare_digest(str(given).encode(), token.encode()):
            abort(403)

    @app.errorhandler(RequestError)
    def request_error(e: RequestError):
        return jsonify({"error": str(e)}), e.status

    @app.errorhandler(PrefDataError)
    def server_error(e: PrefDataError):
        return jsonify({"error": str(e)}), 503

    @app.errorhandler(403)
    def forbidden(_):
        return ("403 Forbidden: this page needs the URL with its token, as printed by `prefdata annotate`\n",
                403, {"Content-Type": "text/plain; charset=utf-8"})

    @app.get("/a/<token>/")
    def page(token):
        return render_template("annotate.html", base=f"/a/{token}/")

    @app.get("/a/<token>/api/state")
    def state(token):
        return jsonify(session.state())

    def body() -> dict:
        data = request.get_json(silent=True)
        if not isinstance(data, dict):
            raise RequestError(400, "expected a JSON object")
        return data

    @app.post("/a/<token>/api/answer")
    def answer(token):
        data = body()
        return jsonify(session.answer(data.get("query"), data.get("answer")))

    @app.post("/a/<token>/api/undo")
    def undo(token):
        return jsonify(session.undo())

    @app.get("/a/<token>/clip/<int:query>/<side>.jpg")
    def clip(token, query, side):
        response = send_file(session.clip(query, side), mimetype="image/jpeg", max_age=3600)
        return response

    return app


def bind(host: str, port: int) -> socket.socket:
    """A listening socket, or a clear error when the port is taken."""
    try:
        return socket.create_server((host, port), backlog=64)
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            raise PrefDataError(f"port {port} on {host} is in use by another program; "
                                "pass --port with a free port (or --port 0 for any)") from None
        raise PrefDataError(f"cannot listen on {host}:{port}: {e.strerror or e}") from None


def is_loopback(host: str) -> bool:
    """Whether ``host`` is reachable from this machine only."""
    try:
        return host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def serve(config: AnnotateConfig, announce: Callable[[str], None] = print) -> None:
    """Check everything, then serve until interrupted. Nothing is written before the port is bound."""
    from werkzeug.serving import make_server

    # One line per request would drown the URL and the answers are in the log anyway.
    logging.getLogger("werkzeug").setLevel(logging.WARNING)

    if config.token is None:
        config.token = secrets.token_urlsafe(16)
    session = AnnotationSession(config)
    sock = bind(config.host, config.port)
    if not is_loopback(config.host):
        print(f"warning: listening on {config.host} over plain HTTP (not encrypted): anyone on the network can "
              "read the page and, with the URL, answer", file=sys.stderr)
    try:
        session.open()
        server = make_server(config.host, sock.getsockname()[1], create_app(session), threaded=True,
                             fd=sock.fileno())
        host, port = server.server_address[:2]
        host = host.decode() if isinstance(host, bytes) else host  # an AF_INET(6) address is text already
        state = session.state()
        if not state["done"]:
            announce(f"rendering the first clips ({session.scene.env}, camera {session.scene.camera!r}) ...")
            session.clip(state["query"], "left")
            session.clip(state["query"], "right")
        url_host = f"[{host}]" if ":" in host else host
        announce(f"annotator {config.annotator}: {state['answered']} of {state['total']} queries answered")
        announce(f"open http://{url_host}:{port}/a/{config.token}/   (Ctrl-C to stop; answers are saved as you go)")
        sys.stdout.flush()
        # SIGTERM (a service manager, `kill`) stops the server as Ctrl-C does.
        previous = signal.signal(signal.SIGTERM, _interrupt)
        try:
            server.serve_forever()  # returns on Ctrl-C: werkzeug swallows the KeyboardInterrupt
        finally:
            signal.signal(signal.SIGTERM, previous)
            server.server_close()
        announce("stopped; every answer given is saved")
    finally:
        sock.close()
        session.close()


def _interrupt(signum, frame) -> None:
    raise KeyboardInterrupt

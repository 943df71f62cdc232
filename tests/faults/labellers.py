"""Many labellers at once, on loopback: ``--servers`` labelling servers on one query file (one
annotator each, as the page works) answering and undoing at once, plus ``--tabs`` clients on one
more server (a person with many tabs open), then one server killed -9 mid-load and restarted.

Each client follows a seeded script: fetch the state, answer the query on screen (left, right, equal
or skip), now and then undo. Checked afterwards:

- no answer lost or duplicated: every request the server acknowledged (HTTP 200) is one event of the
  annotator's log, in the order the server answered them, and no other event is there;
- ``prefdata collect`` on the file equals ``collect`` on a copy whose logs were written by one
  serial replay of the final answers; ``prefdata agreement`` likewise;
- the killed server, restarted, holds every answer it acknowledged before the kill, and at most the
  one in flight besides.

It measures requests a second (all servers together) and the latency percentiles of the answers.
Long version (docs/reliability.md)::

    python tests/faults/labellers.py --servers 20 --tabs 20 --actions 40 --out runs/faults/labellers.json
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
import full_disk as fd  # noqa: E402

SERVE = ["--port", "0", "--ahead", "0", "--width", "32", "--height", "24"]


class Server:
    """``prefdata annotate`` for one annotator, started and read until it prints its URL."""

    def __init__(self, dataset: Path, annotator: str, cwd: Path):
        self.annotator = annotator
        self.proc = subprocess.Popen(["prefdata", "annotate", str(dataset), "--annotator", annotator, *SERVE],
                                     cwd=cwd, env=fd.ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     start_new_session=True)
        self.port, self.token = self._url()

    def _url(self) -> tuple[int, str]:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                raise RuntimeError(f"annotate {self.annotator} ended: {self.proc.stderr.read()[-500:]}")
            m = re.search(r"http://127\.0\.0\.1:(\d+)/a/([^/]+)/", line)
            if m:
                threading.Thread(target=self.proc.stdout.read, daemon=True).start()  # drain
                return int(m.group(1)), m.group(2)
        raise RuntimeError(f"annotate {self.annotator} printed no URL")

    def request(self, method: str, path: str, body: dict | None = None) -> tuple[int, dict, float]:
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=60)
        t0 = time.perf_counter()
        try:
            conn.request(method, f"/a/{self.token}/api/{path}", body=None if body is None else json.dumps(body),
                         headers={"Content-Type": "application/json"})
            r = conn.getresponse()
            data = r.read()
        finally:
            conn.close()
        try:
            payload = json.loads(data) if data else {}
        except ValueError:
            payload = {}
        return r.status, payload, time.perf_counter() - t0

    def kill(self) -> None:
        os.killpg(self.proc.pid, signal.SIGKILL)
        self.proc.wait()

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.kill()


class Client(threading.Thread):
    """A seeded script of answers and undos against one server; records what was acknowledged."""

    def __init__(self, server: Server, actions: int, seed: int, stop: threading.Event | None = None):
        super().__init__(daemon=True)
        self.server, self.actions, self.stop = server, actions, stop
        self.rng = np.random.default_rng(seed)
        self.acked: list[tuple[str, int | None, str | None, float]] = []  # (kind, query, answer, time)
        self.latencies: list[float] = []
        self.requests = 0
        self.errors: list[str] = []
        self.in_flight = False

    def run(self) -> None:
        for _ in range(self.actions):
            if self.stop is not None and self.stop.is_set():
                return
            try:
                status, state, dt = self.server.request("GET", "state")
                self.requests += 1
                if status != 200:
                    self.errors.append(f"state {status}")
                    continue
                if state.get("answered") and self.rng.random() < 0.2:
                    kind, body = "undo", None
                elif state.get("done"):
                    kind, body = "undo", None
                else:
                    kind = "answer"
                    body = {"query": state["query"], "answer": str(self.rng.choice(["left", "right", "equal", "skip"]))}
                self.in_flight = True
                status, _, dt = self.server.request("POST", kind, body)
                self.in_flight = False
                self.requests += 1
                self.latencies.append(dt)
                if status == 200:
                    self.acked.append((kind, None if body is None else body["query"],
                                       None if body is None else body["answer"], time.perf_counter()))
                elif status != 409:  # 409: another tab answered or undid it first, as the page says
                    self.errors.append(f"{kind} {status}")
            except (OSError, http.client.HTTPException) as e:
                if self.stop is not None and self.stop.is_set():
                    return
                self.errors.append(f"{type(e).__name__}: {e}")


def log_events(dataset: Path, annotator: str) -> list[dict]:
    from prefdata.annotate.answers import annotation_dir

    lines = (annotation_dir(dataset) / f"{annotator}.jsonl").read_text().splitlines()
    return [e for e in map(json.loads, lines) if e.get("type") in ("answer", "undo")]


def lost_or_duplicated(clients: list[Client], events: list[dict]) -> list[str]:
    """Acknowledged requests against the log's events (kind and query, in order for one client;
    as a multiset for several)."""
    acked = sorted((c for client in clients for c in client.acked), key=lambda a: a[3])
    want = sorted((k, q if k == "answer" else -1) for k, q, _, _ in acked)
    got = sorted((e["type"], e["query"] if e["type"] == "answer" else -1) for e in events)
    if want == got:
        return []
    return [f"{len(acked)} acknowledged, {len(events)} in the log ({'lost' if len(got) < len(want) else 'extra'})"]


def collect_and_agreement(dataset: Path, cwd: Path, keep: dict | None = None) -> tuple[str, str]:
    out = cwd / f"collected-{dataset.stem}.h5"
    r = subprocess.run(["prefdata", "collect", str(dataset), "--out", str(out), "--force"], cwd=cwd, env=fd.ENV,
                       capture_output=True, text=True)
    if r.returncode:
        raise RuntimeError(f"collect: {r.stderr}")
    a = subprocess.run(["prefdata", "agreement", str(dataset), "--json"], cwd=cwd, env=fd.ENV, capture_output=True,
                       text=True)
    agreement = json.loads(a.stdout) if a.returncode == 0 else {"error": a.stderr}
    agreement.pop("path", None)
    if keep is not None:
        keep.update(collected=out, agreement=agreement)
    # the labelled pairs (the answers' times, the paths and the command line are attributes)
    return json.dumps(fd.h5_arrays(out.read_bytes()), sort_keys=True), json.dumps(agreement, sort_keys=True)


def serial_replay(dataset: Path, copy: Path) -> None:
    """``copy``: the query file with each annotator's final answers written by one AnswerLog, in the
    order the concurrent logs hold them."""
    from prefdata.annotate.answers import AnswerLog, annotation_dir, read_log

    shutil.copyfile(dataset, copy)
    for log in sorted(annotation_dir(dataset).glob("*.jsonl")):
        header, current, order = read_log(log)
        events = {e["query"]: e for e in map(json.loads, log.read_text().splitlines()) if e.get("type") == "answer"}
        target = annotation_dir(copy) / log.name
        target.parent.mkdir(parents=True, exist_ok=True)
        with AnswerLog(target, header["annotator"], header["n_queries"], header["fingerprint"]) as out:
            for q in order:
                e = events[q]
                out.answer(q, current[q].answer, tuple(e["seg"]), swapped=bool(e.get("shown_swapped")))


def campaign(servers: int = 20, tabs: int = 20, actions: int = 40, seed: int = 0, progress: bool = True) -> dict:
    root = Path(tempfile.mkdtemp(prefix="prefdata-labellers-"))
    running: list[Server] = []
    report: dict = {"servers": servers, "tabs": tabs, "actions": actions, "problems": []}
    try:
        subprocess.run(["prefdata", "pairs", "--env", "cheetah", "--n", str(max(actions * 2, 60)), "--episodes", "2",
                        "--heldout", "1", "--out", "q.h5"], cwd=root, env=fd.ENV, check=True, capture_output=True)
        dataset = root / "q.h5"
        t0 = time.perf_counter()
        running = [Server(dataset, f"a{i:02d}", root) for i in range(servers)]
        shared = Server(dataset, "tabs", root)
        running.append(shared)
        report["start_s"] = round(time.perf_counter() - t0, 1)
        if progress:
            print(f"{len(running)} servers up in {report['start_s']} s", file=sys.stderr, flush=True)
        clients = [Client(s, actions, seed * 1000 + i) for i, s in enumerate(running[:-1])]
        many = [Client(shared, actions, seed * 1000 + 500 + i) for i in range(tabs)]
        t0 = time.perf_counter()
        for c in clients + many:
            c.start()
        for c in clients + many:
            c.join()
        wall = time.perf_counter() - t0
        lat = np.array([x for c in clients + many for x in c.latencies])
        report.update(requests=int(sum(c.requests for c in clients + many)), wall_s=round(wall, 1),
                      requests_per_s=round(sum(c.requests for c in clients + many) / wall, 1),
                      latency_ms={"p50": round(1000 * float(np.percentile(lat, 50)), 1),
                                  "p99": round(1000 * float(np.percentile(lat, 99)), 1),
                                  "max": round(1000 * float(lat.max()), 1)},
                      errors=[e for c in clients + many for e in c.errors][:10])
        if report["errors"]:
            report["problems"].append(f"requests failed: {report['errors'][:3]}")
        for c in clients:
            report["problems"] += [f"{c.server.annotator}: {p}" for p in
                                   lost_or_duplicated([c], log_events(dataset, c.server.annotator))]
        report["problems"] += [f"tabs: {p}" for p in lost_or_duplicated(many, log_events(dataset, "tabs"))]
        # a server killed -9 mid-load, restarted: what it acknowledged is there
        victim = running[0]
        stop = threading.Event()
        late = Client(victim, 100 * actions, seed * 1000 + 900, stop)  # still running when the kill comes
        before = len(log_events(dataset, victim.annotator))
        late.start()
        time.sleep(0.5)
        victim.kill()
        stop.set()
        late.join()
        after = log_events(dataset, victim.annotator)[before:]
        acked = len(late.acked)
        if not acked <= len(after) <= acked + 1:
            report["problems"].append(f"killed server: {acked} acknowledged, {len(after)} in its log")
        restarted = Server(dataset, victim.annotator, root)
        running[0] = restarted
        status, state, _ = restarted.request("GET", "state")
        from prefdata.annotate.answers import replay

        expected = len(replay([{"type": "header"}, *log_events(dataset, victim.annotator)], dataset)[0])
        if status != 200 or state.get("answered") != expected:
            report["problems"].append(f"restarted server shows {state.get('answered')} answered, its log {expected}")
        report["kill"] = {"acknowledged_before_kill": acked, "events_after_kill": len(after),
                          "restarted_answered": state.get("answered")}
        for s in running:
            s.stop()
        running = []
        concurrent = collect_and_agreement(dataset, root)
        serial_replay(dataset, root / "serial.h5")
        serial = collect_and_agreement(root / "serial.h5", root)
        if concurrent != serial:
            report["problems"].append("collect or agreement differs from a serial replay of the same answers")
    finally:
        for s in running:
            s.stop()
        shutil.rmtree(root, ignore_errors=True)
    return report


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="Many labelling servers and tabs at once, on loopback.")
    p.add_argument("--servers", type=int, default=20)
    p.add_argument("--tabs", type=int, default=20)
    p.add_argument("--actions", type=int, default=40, help="requests of answers or undos per client")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    report = campaign(args.servers, args.tabs, args.actions, args.seed)
    print(json.dumps({k: v for k, v in report.items()}, indent=1))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=1) + "\n")
    return 1 if report["problems"] else 0


if __name__ == "__main__":
    sys.exit(main())

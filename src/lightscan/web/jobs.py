"""Background jobs of the studio: one at a time, with a state every browser tab reads."""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Literal

from lightscan._core.errors import InputError, LightscanError

__all__ = ["JobBoard", "JobBusyError", "JobState"]

Status = Literal["idle", "running", "done", "failed"]
Report = Callable[[str, int, int], None]


class JobBusyError(InputError):
    """A job was started while another one runs."""


@dataclass(frozen=True)
class JobState:
    """The state of the studio's current (or last) job.

    Attributes
    ----------
    version : int
        Increases with every change; tabs compare it to know whether anything moved.
    job_id : int
        Number of the job (0 before the first one).
    kind : str
        ``"scan"``, ``"calibration"`` or ``""``.
    name : str
        The scan or calibration folder the job writes.
    status : {"idle", "running", "done", "failed"}
    stage : str
        The stage running now (e.g. ``"capture"``).
    done, total : int
        Progress within the stage.
    message : str
        The error of a failed job, or a one-line summary of a finished one.
    result : dict
        JSON-ready figures of a finished job.
    elapsed_s : float
        Seconds since the job started.
    """

    version: int = 0
    job_id: int = 0
    kind: str = ""
    name: str = ""
    status: Status = "idle"
    stage: str = ""
    done: int = 0
    total: int = 0
    message: str = ""
    result: dict[str, Any] = field(default_factory=dict)
    elapsed_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "version": self.version,
            "job_id": self.job_id,
            "kind": self.kind,
            "name": self.name,
            "status": self.status,
            "stage": self.stage,
            "done": self.done,
            "total": self.total,
            "message": self.message,
            "result": dict(self.result),
            "elapsed_s": round(self.elapsed_s, 3),
        }


class JobBoard:
    """Runs one job at a time in a thread and keeps its :class:`JobState`."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._state = JobState()
        self._thread: threading.Thread | None = None
        self._t0 = 0.0
        self._changed = threading.Condition(self._lock)

    @property
    def state(self) -> JobState:
        with self._lock:
            if self._state.status == "running":
                return replace(self._state, elapsed_s=time.monotonic() - self._t0)
            return self._state

    def _update(self, **changes: Any) -> None:
        with self._lock:
            self._state = replace(self._state, version=self._state.version + 1, **changes)
            self._changed.notify_all()

    def wait_for_change(self, version: int, timeout_s: float) -> JobState:
        """Block until the state's version differs from ``version`` or ``timeout_s`` passes."""
        with self._lock:
            self._changed.wait_for(lambda: self._state.version != version, timeout=timeout_s)
        return self.state

    def start(self, kind: str, name: str, work: Callable[[Report], dict[str, Any]]) -> JobState:
        """Start ``work(report)`` in a thread.

        ``work`` returns the job's figures (JSON-ready, with an optional ``"summary"`` line).

        Raises
        ------
        JobBusyError
            While another job runs.
        """
        with self._lock:
            if self._state.status == "running":
                raise JobBusyError(
                    f"job: expected no job running to start a {kind}, got the {self._state.kind} "
                    f"{self._state.name!r} still running"
                )
            self._t0 = time.monotonic()
            self._state = JobState(
                version=self._state.version + 1,
                job_id=self._state.job_id + 1,
                kind=kind,
                name=name,
                status="running",
                stage="starting",
            )
            self._changed.notify_all()
            started = self._state

        def report(stage: str, done: int, total: int) -> None:
            self._update(stage=str(stage), done=int(done), total=int(total))

        def run() -> None:
            try:
                result = work(report)
            except LightscanError as exc:
                self._update(status="failed", message=str(exc), elapsed_s=time.monotonic() - self._t0)
            except Exception as exc:  # a bug: keep the server alive and show it
                traceback.print_exc()
                self._update(
                    status="failed",
                    message=f"{type(exc).__name__}: {exc}",
                    elapsed_s=time.monotonic() - self._t0,
                )
            else:
                self._update(
                    status="done",
                    message=str(result.get("summary", "")),
                    result=result,
                    elapsed_s=time.monotonic() - self._t0,
                )

        self._thread = threading.Thread(target=run, name=f"studio-{kind}", daemon=True)
        self._thread.start()
        return started

    def join(self, timeout_s: float | None = None) -> None:
        """Wait for the running job's thread (tests and shutdown)."""
        thread = self._thread
        if thread is not None:
            thread.join(timeout_s)

"""The ``--sitl`` plant of `companion fly`: its configuration and its child process.

`companion fly --sitl` serves the mission's vehicles with the built-in `sim_bridge` plant on
free UDP ports: by default as a separate process (``python -m sim_bridge --config FILE``, so
plant and companion do not share one GIL), or in a thread of this process (``--sitl-thread``).
Both are configured by :func:`sitl_bridge_config` (the mission mapping of
:mod:`companion.plant`, plus the loopback ports); the process gets it as a JSON file.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from companion.errors import CompanionError
from companion.mission.schema import Mission
from companion.offboard.runner import ExitStatus
from companion.plant import bridge_config_for

if TYPE_CHECKING:
    from sim_bridge.config import BridgeConfig

_ROOT = Path(__file__).resolve().parents[1]

#: The plant waits this long [wall s] for a period's setpoints in ``--sitl --lockstep``.
LOCKSTEP_PLANT_TIMEOUT_S = 5.0


class SitlBridgeError(CompanionError):
    """The ``--sitl`` plant could not be started (nothing was armed)."""

    exit_code = ExitStatus.PREFLIGHT_FAILED.exit_code


def sitl_bridge_config(mission: Mission, speed: float, local_base: int, remote_base: int,
                       boot_heading: str = "north", gcs_port: int | None = None,
                       **extra: Any) -> BridgeConfig:
    """Build the `sim_bridge` configuration of ``--sitl``.

    The mission's vehicles (:func:`companion.plant.bridge_config_for`) on loopback ports
    ``local_base + i`` (plant) and ``remote_base + i`` (companion); a GCS link to ``gcs_port``
    (``--gcs-port``, its local ports anywhere free) or none.  ``extra``: more BridgeConfig fields
    (lockstep settings, ``record_setpoint_arrivals``, signing, control port).  Raises
    :class:`SitlBridgeError` for a setting the plant refuses (nothing has been started then).
    """
    try:
        return bridge_config_for(mission, boot_heading=boot_heading, speed=speed,
                                 local_base_port=local_base, remote_base_port=remote_base,
                                 remote_host="127.0.0.1", bind_host="127.0.0.1",
                                 gcs_remote_port=gcs_port or None, gcs_local_base_port=0,
                                 **extra)
    except ValueError as exc:        # a boot heading or plant setting the plant refuses
        raise SitlBridgeError(f"--sitl plant: {exc}") from exc


def free_port_blocks(n: int) -> tuple[int, int]:
    """Two blocks of ``n`` free UDP ports: the plant's and the companion's."""
    from sim_bridge.config import free_udp_port_block

    # a random start: two `companion fly --sitl` started at once (parallel tests, several
    # users of one machine) probing from the same fixed port raced for the same block
    a = free_udp_port_block(n)
    b = free_udp_port_block(n, start=a + n + 10)
    return a, b


def lockstep_bridge_fields(period_s: float) -> dict:
    """BridgeConfig fields of the strict lockstep that ``--sitl --lockstep`` runs."""
    period_ms = period_s * 1000.0
    if abs(period_ms - round(period_ms)) > 1e-6 or round(period_ms) % 10:
        raise SitlBridgeError(
            f"--lockstep needs a setpoint period that is a multiple of 10 ms (the plant's "
            f"ATTITUDE stream, which paces the companion, is 100 Hz); got {period_ms:g} ms")
    return dict(lockstep=True, lockstep_strict=True, lockstep_period_s=period_s,
                lockstep_timeout_s=LOCKSTEP_PLANT_TIMEOUT_S)


class BridgeProcess:
    """``python -m sim_bridge --config FILE`` as a child process of ``companion fly --sitl``.

    ``config`` (a BridgeConfig) is written to a temporary JSON file the child reads; a signing
    key never goes into it: the child reads ``signing_key_file`` itself.
    :meth:`start` launches it in its own session (a Ctrl-C on the terminal reaches only the
    companion, which must keep the plant running while it lands the vehicles) and waits until
    every socket is bound (``--ready-file``); if it exits or times out first,
    :class:`SitlBridgeError` carries the end of its log.  :meth:`stop` sends SIGTERM, waits, and
    kills it if needed.  The child also watches its parent (``--parent-pid``) and exits when the
    companion is gone, so it never outlives it.  Output goes to ``log_path``; on exit the child
    writes its counters to :attr:`stats_path` (read with :meth:`stats`).
    """

    def __init__(self, config: BridgeConfig, log_path: str | Path, *,
                 signing_key_file: str | Path | None = None, start_timeout_s: float = 300.0,
                 python: str = sys.executable) -> None:
        self.name = "sim_bridge"
        self.log_path = Path(log_path)
        self._tmp = tempfile.mkdtemp(prefix="sim_bridge-")
        self.config_path = Path(self._tmp) / "plant.json"
        self.ready_path = Path(self._tmp) / "ready.json"
        self.stats_path = Path(self._tmp) / "stats.json"
        self.start_timeout_s = start_timeout_s
        self.proc: subprocess.Popen | None = None
        self.ready: dict | None = None
        config.write_json(self.config_path)
        self.command = [python, "-m", "sim_bridge", "--config", str(self.config_path),
                        "--ready-file", str(self.ready_path), "--stats-file",
                        str(self.stats_path), "--parent-pid", str(os.getpid())]
        if signing_key_file is not None:
            self.command += ["--signing-key-file", str(signing_key_file)]   # the path only

    def start(self) -> BridgeProcess:
        """Launch and wait until the plant's sockets are bound."""
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(
            [str(_ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
        with open(self.log_path, "ab") as log:
            try:
                self.proc = subprocess.Popen(self.command, stdin=subprocess.DEVNULL, stdout=log,
                                             stderr=subprocess.STDOUT, env=env,
                                             start_new_session=True)
            except OSError as exc:
                raise SitlBridgeError(f"cannot start {self.name} ({self.command[0]}): {exc}") \
                    from exc
        try:
            deadline = time.monotonic() + self.start_timeout_s
            while True:
                if self.ready_path.exists():
                    self.ready = json.loads(self.ready_path.read_text())
                    return self
                rc = self.proc.poll()
                if rc is not None:
                    raise SitlBridgeError(
                        f"{self.name} exited with status {rc} before binding its ports "
                        f"(log {self.log_path}):\n{self._log_tail()}")
                if time.monotonic() > deadline:
                    raise SitlBridgeError(
                        f"{self.name} did not bind its ports within {self.start_timeout_s:g} s "
                        f"(log {self.log_path}):\n{self._log_tail()}")
                time.sleep(0.02)
        except BaseException:
            self.stop()
            raise

    def _log_tail(self, n: int = 15) -> str:
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return "(no log)"
        return "\n".join(lines[-n:]) or "(empty log)"

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """SIGTERM, wait, SIGKILL if still running; return the exit status (idempotent)."""
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout_s)
        return p.returncode

    @property
    def running(self) -> bool:
        """Whether the child process was started and has not exited."""
        return self.proc is not None and self.proc.poll() is None

    def stats(self) -> dict | None:
        """Return the child's exit report (sim/wall time, lockstep timeouts, counters), if any."""
        try:
            return json.loads(self.stats_path.read_text())
        except (OSError, ValueError):
            return None

    def __enter__(self) -> BridgeProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class FaultProxyProcess(BridgeProcess):
    """``python -m sim_bridge.faultproxy`` as a child process of ``companion fly --sitl``.

    Started for ``--link-faults``, in its own process: in ours it would take the interpreter
    from the flight loop at every datagram.  Same start / stop / stats as
    :class:`BridgeProcess`.
    """

    def __init__(self, n: int, listen_base: int, target_base: int, spec_text: str,
                 log_path: str | Path, control_port: int | None = None, speed: float = 1.0,
                 python: str = sys.executable) -> None:
        self.name = "faultproxy"
        self.log_path = Path(log_path)
        self._tmp = tempfile.mkdtemp(prefix="faultproxy-")
        self.ready_path = Path(self._tmp) / "ready.json"
        self.stats_path = Path(self._tmp) / "stats.json"
        self.start_timeout_s = 60.0
        self.proc = None
        self.ready = None
        self.command = [python, "-m", "sim_bridge.faultproxy", "--vehicles", str(n),
                        "--listen-base", str(listen_base), "--target-base", str(target_base),
                        "--faults", spec_text, "--ready-file", str(self.ready_path),
                        "--stats-file", str(self.stats_path), "--parent-pid", str(os.getpid()),
                        "--speed", f"{speed:g}"]
        if control_port is not None:
            self.command += ["--control-port", str(control_port)]

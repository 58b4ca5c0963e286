# SPDX-License-Identifier: Apache-2.0
"""``vtolft run``: the ROS 2 closed loop as separate processes, recorded to a rosbag2 MCAP bag.

Starts the recorder, position_controller, attitude_controller and plant_simulator (the same
executables ``ros2 run vtolft_ros <node>`` starts, each with its own params file), waits until they
are connected, plays the scenario's fault and wind schedule on ``/vtol/fault`` and ``/vtol/wind``,
reports the sim time as it advances (to a ``progress`` callback), stops everything at the end,
finalises the bag and returns the same summary as ``vtolft sim``. Its warnings go to the
``logging`` logger ``vtolft_ros.orchestrate``; the command line (``vtolft run``, in
:mod:`vtolft_ros.cli`) parses the options, shows the progress bar and the warnings and prints the summary.

Isolation: unless ``--domain-id`` is given, each run reserves a free ROS domain id (a lock file
per id under the temp dir) and uses localhost-only discovery, so concurrent runs never cross-talk.

Failures (a node dies, the loop stalls, Ctrl-C / SIGTERM): everything is stopped, the bag of what
was recorded is finalised, and the run exits non-zero naming the node and its last log lines
(status 2; 130 / 143 for SIGINT / SIGTERM). If the recorder itself dies, its ``.part`` file is
recovered into a readable bag (all completed chunks) and the run says so. Everything (scenario,
``--param`` overrides, the paper's conditions, ``--out``, options) is validated before the first
process starts. Input rejections the nodes report on ``/diagnostics`` are relayed as warnings
and summarised in the result (``inputs_rejected``).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import math
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .core import params as P
from .core.schedule import schedule_plan
from .errors import EXIT_CANNOT_KEEP_UP, NODE_EXIT_NOT_ACKNOWLEDGED, ConfigError, RunError, VtolftError
from .resources import config_dir
from .summary import json_safe
from .topics import (ALL_TOPICS, DEFAULT_NAMESPACE, ENDED, PLANT_STATUS, READY, RECORDER_STATUS,
                     STATUS_TOPICS, parse_status, resolve)

#: the run's warnings for its user (the app shows them: `vtolft run` on stderr, above its progress bar)
log = logging.getLogger(__name__)

NODES = ("position_controller", "attitude_controller", "plant_simulator")
#: executable -> its module (``python -m``)
MODULES = {**{n: f"vtolft_ros.nodes.{n}" for n in (*NODES, "loop", "scenario_player", "fault_estimator")},
           "recorder": "vtolft_ros.bag.recorder"}
#: the diagnostic node `vtolft run` adds when the controller has estimates (never part of the loop's barriers)
DIAG_NODE = "fault_estimator"

#: longest wall time the recorder may stay stopped (SIGSTOP, Ctrl-Z) before the run is ended: Fast DDS drops
#: a participant silent for its lease (20 s), and what is published then never reaches the bag (README)
RECORDER_STOPPED_LIMIT_S = 10.0


# ------------------------------------------------------------------------------------------------
# environment

def ament_env(env: dict) -> dict:
    """AMENT_PREFIX_PATH including this interpreter's prefix (the wheels do not set it)."""
    env = dict(env)
    parts = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in parts:
        parts.append(sys.prefix)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(parts)
    return env


def run_env(domain: int) -> dict:
    """The environment of a run's processes: ROS tools found (:func:`ament_env`), domain ``domain`` with
    localhost-only discovery, unbuffered output (their logs are read live)."""
    env = ament_env(os.environ)
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1",
               **fastdds_profile_env(env))
    return env


#: the Fast DDS profile of a run (config/fastdds_profiles.xml: its reliable writers' heartbeat period)
FASTDDS_PROFILE = "fastdds_profiles.xml"
_PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def fastdds_profile_env(env) -> dict:
    """``{FASTRTPS_DEFAULT_PROFILES_FILE: <config>/fastdds_profiles.xml}``, or {} if ``env`` names a profile
    file already (the user's is kept) or the file is not installed."""
    if any(env.get(k) for k in _PROFILE_VARS):
        return {}
    with contextlib.suppress(ConfigError):
        path = config_dir() / FASTDDS_PROFILE
        if path.is_file():
            return {_PROFILE_VARS[0]: str(path)}
    return {}


#: the recorder's Fast DDS profile (config/fastdds_recorder.xml: UDP on the loopback interface, no shared memory)
RECORDER_PROFILE = "fastdds_recorder.xml"


def recorder_env(env) -> dict:
    """The recorder's environment in a run whose environment is ``env``: the recorder takes the loop's messages
    over UDP on 127.0.0.1 instead of shared memory (config/fastdds_recorder.xml says why), with
    ``ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT`` (with LOCALHOST, rmw_fastrtps ignores a profile's
    transports; the profile keeps it as local). ``env`` unchanged if it does not use LOCALHOST, names a
    profile of its own (not :func:`fastdds_profile_env`'s) or the file is not installed."""
    own = fastdds_profile_env({})
    if env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST" or not own:
        return dict(env)
    if any(env.get(k) and env.get(k) != own[_PROFILE_VARS[0]] for k in _PROFILE_VARS):
        return dict(env)
    path = Path(own[_PROFILE_VARS[0]]).with_name(RECORDER_PROFILE)
    if not path.is_file():
        return dict(env)
    return {**env, _PROFILE_VARS[0]: str(path), "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}


@contextlib.contextmanager
def environ_restored(keys):
    """Give the caller its environment variables ``keys`` back (as they were, or unset) after the block."""
    saved = {k: os.environ.get(k) for k in keys}
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def node_command(name: str) -> list:
    """The executable `ros2 run vtolft_ros <name>` would start, else ``python -m <module>``."""
    with contextlib.suppress(Exception):
        os.environ.update({"AMENT_PREFIX_PATH": ament_env(os.environ)["AMENT_PREFIX_PATH"]})
        from ament_index_python.packages import get_package_prefix
        exe = Path(get_package_prefix("vtolft_ros")) / "lib" / "vtolft_ros" / name
        if exe.is_file() and os.access(exe, os.X_OK):
            return [str(exe)]
    return [sys.executable, "-m", MODULES[name]]


class RunInterrupted(RunError):
    """The run was stopped by SIGINT / SIGTERM (exit status 128 + signal number)."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = signum


def _exit_text(code) -> str:
    if code is None:
        return "is still running"
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"was killed by {signal.Signals(-code).name}"
        return f"was killed by signal {-code}"
    return f"exited with status {code}"


def _parent_pid(pid: int) -> int:
    with contextlib.suppress(OSError, ValueError, IndexError):
        return int(Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[1])
    return 0


def _ancestors() -> set:
    """This process and its ancestors (pids)."""
    out, pid = set(), os.getpid()
    while pid > 1 and pid not in out:
        out.add(pid)
        pid = _parent_pid(pid)
    return out


class DomainLease:
    """Reserve a ROS domain id for this process's lifetime with a lock file (no other run takes it).

    The holder writes its pid beside the lock (``N.pid``). An explicit ``domain_id`` that another vtolft run holds is
    refused (two runs in one domain cross-talk: each would take the other's messages), unless the
    holder is this process or one of its ancestors: a script or test that reserved the domain for the
    runs it starts.
    """

    def __init__(self, domain_id: int | None = None):
        self.fh = None
        d = Path(tempfile.gettempdir()) / "vtolft_domains"
        d.mkdir(exist_ok=True)
        ids = [domain_id] if domain_id is not None else random.sample(range(1, 102), 101)
        for i in ids:
            path = d / f"{i}.lock"
            pid_file = d / f"{i}.pid"
            fh = open(path, "a")
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                fh.close()
                holder = 0
                with contextlib.suppress(OSError, ValueError):
                    holder = int(pid_file.read_text().strip() or 0)
                if domain_id is not None:
                    if holder and holder in _ancestors():
                        self.id = domain_id   # reserved for us by our caller
                        return
                    who = f"pid {holder}" if holder else "pid unknown"
                    raise RunError(f"--domain-id {domain_id}: domain id {domain_id} is in use by another vtolft run "
                                   f"({who}, lock {path}); two runs in one domain take each other's messages. "
                                   "Omit --domain-id (a free one is reserved) or choose another id")
                continue
            with contextlib.suppress(OSError):
                tmp = pid_file.with_name(f"{i}.pid.{os.getpid()}")
                tmp.write_text(str(os.getpid()))
                os.replace(tmp, pid_file)
            self.fh, self.id, self._pid_file = fh, i, pid_file
            return
        raise RunError("no free ROS domain id in 1..101 (all reserved by running vtolft runs); pass --domain-id")

    def release(self):
        if self.fh is not None:
            with contextlib.suppress(OSError):
                if self._pid_file.read_text().strip() == str(os.getpid()):
                    self._pid_file.unlink()
            self.fh.close()
            self.fh = None


# ------------------------------------------------------------------------------------------------
# processes

#: runs a command so that it gets SIGTERM when the orchestrator dies (even by SIGKILL): prctl(
#: PR_SET_PDEATHSIG) in a tiny interpreter that then execs the command (the setting survives exec).
#: Done in a process of its own rather than a preexec_fn: the orchestrator has DDS threads by then,
#: and a preexec_fn that loads libraries after fork can deadlock.
_DIE_WITH_PARENT = (
    "import ctypes, os, sys\n"
    "try:\n"
    "    ctypes.CDLL(None, use_errno=True).prctl(1, 15, 0, 0, 0)\n"      # PR_SET_PDEATHSIG, SIGTERM
    "except Exception:\n"
    "    pass\n"
    "if os.getppid() != int(sys.argv[1]):\n"
    "    sys.exit(143)\n"                                                   # the parent died before prctl
    "os.execvp(sys.argv[2], sys.argv[2:])\n")


def die_with_parent(cmd: list) -> list:
    """``cmd`` wrapped so that its process stops (SIGTERM, as on Ctrl-C) when this process dies; Linux."""
    if not sys.platform.startswith("linux"):
        return list(cmd)
    return [sys.executable, "-S", "-c", _DIE_WITH_PARENT, str(os.getpid()), *cmd]


class Proc:
    def __init__(self, name: str, cmd: list, log: Path, env: dict):
        self.name, self.cmd, self.log = name, cmd, log
        self.fh = open(log, "wb")
        self.p = subprocess.Popen(die_with_parent(cmd), stdout=self.fh, stderr=subprocess.STDOUT, env=env,
                                  stdin=subprocess.DEVNULL, start_new_session=True)

    def alive(self) -> bool:
        return self.p.poll() is None

    def state(self) -> str:
        """The kernel's process state letter (R, S, T = stopped, Z, ...; '' if gone)."""
        with contextlib.suppress(OSError, IndexError):
            return Path(f"/proc/{self.p.pid}/stat").read_text().rpartition(")")[2].split()[0]
        return ""

    def text(self) -> str:
        with contextlib.suppress(OSError):
            return self.log.read_text(errors="replace")
        return ""

    def tail(self, n: int = 12) -> str:
        return "\n".join(self.text().strip().splitlines()[-n:])

    def stop(self, sig=signal.SIGINT, timeout: float = 5.0) -> int | None:
        if self.alive():
            try:
                if self.state() in ("T", "t"):        # stopped (SIGSTOP, Ctrl-Z, a debugger): continue it first
                    self.p.send_signal(signal.SIGCONT)
                self.p.send_signal(sig)
                self.p.wait(timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(5)
        self.fh.close()
        return self.p.returncode


class Listener:
    """An rclpy context and node of its own in ``domain`` (the orchestrator's, the bench's), hearing the latched
    run status of the processes (:data:`vtolft_ros.topics.STATUS_TOPICS`): what the orchestrator waits for (the
    recorder's ``ready``, the plant's ``ended`` report) instead of reading their logs. ``latest[rel]`` is the
    last report (a dict, see :func:`vtolft_ros.topics.parse_status`) of topic ``rel`` (e.g.
    ``"plant_simulator/status"``)."""

    def __init__(self, domain: int, namespace: str = DEFAULT_NAMESPACE, name: str = "vtolft_listener"):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticStatus

        from .nodes.common import LATCHED_QOS, make_executor
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"     # as the processes of a run (localhost only)
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node(name, namespace=namespace, context=self.ctx, enable_rosout=False,
                                      start_parameter_services=False)
        self.ex = make_executor(self.ctx)
        self.ex.add_node(self.node)
        self.latest: dict = {}
        for t in STATUS_TOPICS:
            def on_status(msg, rel=t.name):
                rep = parse_status((kv.key, kv.value) for kv in msg.values)
                rep["message"] = msg.message
                self.latest[rel] = rep
            self.node.create_subscription(DiagnosticStatus, t.name, on_status, LATCHED_QOS)

    def state(self, topic) -> str | None:
        """The state (``ready``, ``running``, ``ended``, ...) last reported on ``topic`` (a Topic), or None."""
        return (self.latest.get(topic.name) or {}).get("state")

    def spin(self, seconds: float):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            # spin_once: EventsExecutor.spin_until_future_complete keeps a Python object per call
            # (50 calls/s here: +2 MB in a 10-minute run; nodes.common.spin_until_done)
            self.ex.spin_once(timeout_sec=min(0.02, max(1e-3, end - time.monotonic())))

    def wait_state(self, topic, state: str, proc: Proc | None, timeout: float, interrupted=lambda: False) -> bool:
        """Spin until ``topic`` reports ``state``; False on timeout, if ``proc`` died, or ``interrupted()``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.state(topic) == state:
                return True
            if (proc is not None and not proc.alive()) or interrupted():
                return False
            self.spin(0.05)
        return self.state(topic) == state

    def close(self):
        try:
            self.node.destroy_node()
            self.ex.shutdown()
        finally:
            self.ctx.try_shutdown()


# ------------------------------------------------------------------------------------------------
# the run

def _sensors_param(sens) -> str:
    """The plant's ``sensors`` parameter for a scenario's measured state: a profile or a scenario file's own."""
    if sens is None:
        return "off"
    from .core.sensors import PROFILES
    if sens == PROFILES.get(sens.profile):
        return sens.profile
    return ""    # the scenario file's own sensors section (the plant reads the same file)


_NAMESPACE_RE = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)+$")


def check_namespace(ns: str) -> str:
    if not isinstance(ns, str) or not _NAMESPACE_RE.match(ns) or "__" in ns:
        raise ConfigError(f"--namespace {ns!r}: not a valid ROS namespace (absolute, tokens of letters, digits and "
                          "single underscores not starting with a digit, e.g. /vtol or /fleet/uav2)")
    return ns


def write_node_params(params_dir: Path, sc, controller: str, mode: str, *, namespace=DEFAULT_NAMESPACE,
                      duration=None, time_scale=1.0, stall_timeout=10.0, allow_violations=False,
                      recorder_present=True, composed=False, diagnosis=False, drain_timeout=None) -> dict:
    """Write each node's params file (``<node>.yaml``, and ``loop.yaml`` if ``composed``) for a run of
    ``sc``; returns {node: path}. Used by `vtolft run`, the bench and ``launch/sim.launch.py``.

    Each file holds exactly what its node declares (:func:`vtolft_ros.core.params.node_parameters`). The
    plant gets the lockstep input barriers of the scenario's fault/wind schedule and waits for the
    recorder's subscriptions if ``recorder_present``, and the fault_estimator's if ``diagnosis`` (it gets
    its own file then; the composed loop always holds it, with ``diagnosis.enabled`` false without). The
    controllers get their nominal model (the vehicle x the scenario's model_error) as ``model.*``.
    """
    params_dir = Path(params_dir)
    params_dir.mkdir(parents=True, exist_ok=True)
    _events, barriers = schedule_plan(sc)
    duration = sc.duration if duration is None else float(duration)
    common = {"scenario": str(Path(sc.source).resolve()) if sc.source else sc.name, "controller": controller,
              "mode": mode, "use_sim_time": True, "recorder_present": bool(recorder_present),
              "allow_violations": bool(allow_violations),
              "drain_timeout": float(P.NodeOptions.drain_timeout if drain_timeout is None else drain_timeout),
              # every loop node: the controllers' realtime timers run at rate x time_scale, as the plant does
              "time_scale": float(time_scale)}
    paths, flat = {}, {}
    nodes = (*NODES, DIAG_NODE) if diagnosis or composed else NODES
    for n in nodes:
        opts = dict(common)
        prm = sc.params if n == "plant_simulator" else sc.model_params()
        if n == DIAG_NODE and not diagnosis:
            prm = P.replace(prm, diagnosis={"enabled": False})
        if n == "plant_simulator":
            # the controllers, the recorder and (if it runs) the fault_estimator listen before the plant starts
            opts.update(duration=duration, wait_subscribers=(3 if recorder_present else 2) + (1 if diagnosis else 0),
                        stall_timeout=float(stall_timeout),
                        input_barriers=[float(t) for t, _ in barriers] if mode == "lockstep" else [-1.0],
                        input_barrier_counts=[int(c) for _, c in barriers] if mode == "lockstep" else [0],
                        sensors=_sensors_param(sc.sensors))
        flat[n] = P.node_parameters(n, prm, controller, opts)
        paths[n] = P.write_params_file(params_dir / f"{n}.yaml", {"/**": flat[n]})
    if composed:
        # one file: what all three nodes share under /**, each node's own parameters in its section
        shared = {k: v for k, v in flat["position_controller"].items()
                  if all(k in flat[n] and flat[n][k] == v for n in NODES)}
        sections = {"/**": shared}
        for n in nodes:
            own = {k: v for k, v in flat[n].items() if k not in shared}
            if own:
                sections[f"{namespace.rstrip('/')}/{n}"] = own
        paths["loop"] = P.write_params_file(params_dir / "loop.yaml", sections)
    return paths


def write_recorder_params(path: Path, bag: Path, namespace=DEFAULT_NAMESPACE, foxglove_port: int = 0, *,
                          topics=None, use_sim_time: bool = True) -> Path:
    """The recorder's params file: every topic of the contract under ``namespace`` (or ``topics``, a list of
    (absolute name, type)) into ``bag`` (and live on the Foxglove WebSocket port ``foxglove_port`` if > 0)."""
    if topics is None:
        topics = [(resolve(t, namespace), t.type) for t in ALL_TOPICS]
    opts = P.make_group(P.RecorderOptions, {"output": str(bag), "topics": [n for n, _ in topics],
                                              "types": [ty for _, ty in topics], "qos_depth": 0,
                                              "foxglove_port": int(foxglove_port or 0)}, where="recorder")
    values = {k: getattr(opts, k) for k in ("output", "topics", "types", "qos_depth", "foxglove_port")}
    return P.write_params_file(path, {"/**": {**values, "use_sim_time": bool(use_sim_time)}})


def run_description(sc, controller: str, mode: str, duration: float, namespace=DEFAULT_NAMESPACE, *,
                    composed=False, domain_id=None, source="vtolft run") -> dict:
    """What the analysis needs to know about a run (stored as ``vtolft_run.json`` beside the bag)."""
    from .bag.sim_bag import realism_info
    return {"scenario": sc.name, "controller": controller, "mode": mode, "composed": bool(composed),
            "duration_s": float(duration), "steady_state_start": sc.steady_state_start,
            "ct_threshold": sc.ct_threshold, "ct_hold": sc.ct_hold, "namespace": namespace, "domain_id": domain_id,
            "preset": sc.preset, "source": source, **realism_info(sc)}


class Run:
    def __init__(self, scenario, controller: str, mode: str, out: Path, *, namespace=DEFAULT_NAMESPACE,
                 domain_id=None, duration=None, time_scale=1.0, progress=None, stall_timeout=10.0,
                 allow_violations=False, composed=False, foxglove_port=0, diagnosis=None, record=True,
                 drain_timeout=None):
        self.foxglove_port = int(foxglove_port or 0)
        #: start the recorder (False: the loop alone, as the bench measures it; no bag, no analysis)
        self.record = bool(record)
        self.sc, self.controller, self.mode, self.out = scenario, controller, mode, Path(out)
        self.composed = bool(composed)
        from .core.fault_estimator import estimator_time_constants
        #: run the fault_estimator (default: when the controller publishes estimates and diagnosis.enabled)
        self.diagnosis = (estimator_time_constants(controller, scenario.params) is not None
                          and scenario.params.diagnosis.enabled) if diagnosis is None else bool(diagnosis)
        #: the process whose exit ends the run: the plant, or the composed loop holding it
        self.plant_proc = "loop" if self.composed else "plant_simulator"
        self.ns = namespace
        self.domain_id = domain_id
        self.duration = scenario.duration if duration is None else float(duration)
        self.time_scale = time_scale
        #: called with the sim time (s) each time it advances (`vtolft run`: its progress bar), or None
        self.progress = progress or None
        self.stall_timeout = stall_timeout
        #: wall s each node may wait at its end for the recorder's acknowledgements (then it exits 6)
        self.drain_timeout = P.NodeOptions.drain_timeout if drain_timeout is None else float(drain_timeout)
        self.allow_violations = bool(allow_violations)
        self.procs: dict[str, Proc] = {}
        self.interrupted = None
        self.interrupted_signum = None
        self.rejections: dict = {}      # node status name -> {topic: count} (from /diagnostics)
        self.superseded: dict = {}      # node -> {topic: fault/wind messages replaced before use (floods)}
        self.floods: dict = {}          # node -> {topic: diagnostics periods with a flood}
        self._plant_ended = False       # the plant reported its end: later WARNs are the shutdown's
        self._recorder_stopped_since = None     # wall time the recorder was first seen stopped (state T)
        self._warned: dict = {}
        #: (result, rundata) of the bag's analysis once a recorded run finished (the report reuses it)
        self.analysis = None

    def _on_signal(self, signum, frame):
        self.interrupted = signal.Signals(signum).name
        self.interrupted_signum = signum

    def _interrupted(self, where: str):
        return RunInterrupted(f"interrupted ({self.interrupted}) {where}", self.interrupted_signum)

    def prepare_out(self) -> Path:
        """Validate --out and create the run directory (before any process starts); returns the bag path."""
        out = self.out
        bag = out / "bag"
        if out.exists() and not out.is_dir():
            raise ConfigError(f"--out {out}: exists and is not a directory; give a run directory")
        if bag.exists() and self.record:
            raise ConfigError(f"{bag} already exists; choose another --out (recorded runs are never overwritten)")
        try:
            (out / "params").mkdir(parents=True, exist_ok=True)
            (out / "logs").mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"--out {out}: cannot create the run directory ({exc.strerror or exc}); choose a "
                              "writable location") from None
        if not os.access(out, os.W_OK):
            raise ConfigError(f"--out {out}: not writable; choose a writable location")
        return bag

    def execute(self) -> dict:
        bag = self.prepare_out()
        lease = DomainLease(self.domain_id)
        old = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        # _execute points this process's ROS environment at the run's domain (its own rclpy node needs it):
        # give the caller its environment back (a test process or a study running several Runs)
        try:
            with environ_restored(("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "AMENT_PREFIX_PATH")):
                return self._execute(bag, lease.id)
        finally:
            for s, h in old.items():
                signal.signal(s, h)
            lease.release()

    def command(self, name: str) -> list:
        """The command that starts executable ``name`` (before its ``--ros-args``); the bench wraps it."""
        return node_command(name)

    def _start(self, name, env):
        """Start executable ``name`` with its params file (``params/<name>.yaml``)."""
        rec = self.procs.get("recorder")
        extra = ("-p", f"recorder_pid:={rec.p.pid}") if name != "recorder" and rec is not None else ()
        cmd = self.command(name) + ["--ros-args", "--params-file", str(self.out / "params" / f"{name}.yaml"),
                                    "-r", f"__ns:={self.ns}", *extra]
        self.procs[name] = Proc(name, cmd, self.out / "logs" / f"{name}.log",
                                recorder_env(env) if name == "recorder" else env)

    def _execute(self, bag: Path, domain: int) -> dict:
        from diagnostic_msgs.msg import DiagnosticArray
        from rosgraph_msgs.msg import Clock
        from .nodes.common import LOOP_QOS
        from .nodes.scenario_player import SchedulePlayer

        env = run_env(domain)
        os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "AMENT_PREFIX_PATH")})
        sc, out = self.sc, self.out
        events, barriers = schedule_plan(sc)
        scen_file = out / "params" / "scenario.yaml"
        scen_file.write_text(Path(sc.source).read_text() if sc.source and Path(sc.source).is_file() else "")
        write_node_params(out / "params", sc, self.controller, self.mode, namespace=self.ns, duration=self.duration,
                          time_scale=self.time_scale, stall_timeout=self.stall_timeout,
                          allow_violations=self.allow_violations, recorder_present=self.record, composed=self.composed,
                          diagnosis=self.diagnosis, drain_timeout=self.drain_timeout)
        if self.record:
            write_recorder_params(out / "params" / "recorder.yaml", bag, self.ns, self.foxglove_port)
        info = run_description(sc, self.controller, self.mode, self.duration, self.ns, composed=self.composed,
                               domain_id=domain)

        # the orchestrator's own node, in a context of its own (rclpy's signal handlers stay off: ours are in place)
        ls = Listener(domain, self.ns, name="vtolft_orchestrator")
        node, spin = ls.node, ls.spin
        clock = {"t": -1.0}
        player = SchedulePlayer(node, events)

        def on_clock(m):
            # play what is due at once: in lockstep the plant holds at each scheduled time until it arrives
            clock["t"] = t = m.clock.sec + m.clock.nanosec * 1e-9
            player.play(t)
        node.create_subscription(Clock, "/clock", on_clock, LOOP_QOS)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, LOOP_QOS)
        failure = None
        end_info = {}
        try:
            if self.record:
                self._start("recorder", env)
                rec = self.procs["recorder"]
                # its latched status: every subscription exists
                if not ls.wait_state(RECORDER_STATUS, READY, rec, 30.0, lambda: bool(self.interrupted)):
                    if self.interrupted:
                        raise self._interrupted("while starting")
                    raise RunError(self._died("recorder", _exit_text(rec.p.returncode) if not rec.alive() else
                                              f"did not report ready on {resolve(RECORDER_STATUS, self.ns)} within 30 s"))
            if self.foxglove_port:
                log.warning(f"vtolft: Foxglove live view on ws://127.0.0.1:{self.foxglove_port} (Foxglove: Open "
                            "connection > Foxglove WebSocket; layout share/vtolft_ros/foxglove/vtolft.json)")
            diag = (DIAG_NODE,) if self.diagnosis else ()
            for name in ("loop",) if self.composed else ("position_controller", "attitude_controller", *diag,
                                                          "plant_simulator"):
                self._start(name, env)
            # wait until the plant and the recorder hear our inputs
            t_end = time.monotonic() + 30.0
            while not player.matched(2 if self.record else 1):
                self._check_alive()
                if self.interrupted:
                    raise self._interrupted("while starting")
                if time.monotonic() > t_end:
                    raise RunError("nodes did not connect within 30 s (plant_simulator/recorder do not subscribe to "
                                   f"{self.ns}/fault and {self.ns}/wind); logs in {out / 'logs'}")
                spin(0.05)
            last_t, last_change = -1.0, time.monotonic()
            while True:
                spin(0.02)
                t = clock["t"]
                player.play(t)
                if t != last_t:
                    if self.progress is not None and t > max(last_t, 0.0):
                        self.progress(t)
                    last_t, last_change = t, time.monotonic()
                plant = self.procs[self.plant_proc]
                if not plant.alive():
                    # its end report, published (latched) before it exited: at most a spin away
                    t_wait = time.monotonic() + 2.0
                    while ls.state(PLANT_STATUS) != ENDED and time.monotonic() < t_wait:
                        spin(0.02)
                    end_info = dict(ls.latest[PLANT_STATUS.name]) if ls.state(PLANT_STATUS) == ENDED else {}
                    if end_info.get("cannot_keep_up") or plant.p.returncode == EXIT_CANNOT_KEEP_UP:
                        raise RunError(f"{self.plant_proc}: {end_info.get('end_reason', 'cannot keep up')}",
                                       exit_code=EXIT_CANNOT_KEEP_UP)
                    # exit 6 after its end report: the run ended; the recorder had not acknowledged everything
                    # it published (the bag's state says so below)
                    if plant.p.returncode not in (0, NODE_EXIT_NOT_ACKNOWLEDGED) or not end_info:
                        reason = end_info.get("end_reason") or _exit_text(plant.p.returncode) + (
                            f" without reporting its end on {resolve(PLANT_STATUS, self.ns)}"
                            if plant.p.returncode == 0 else "")
                        raise RunError(self._died(self.plant_proc, reason) + self._stopped_hint()
                                       + self._rejection_hints())
                    break
                self._check_alive(t)
                if self.interrupted:
                    raise self._interrupted(f"at sim time {max(t, 0):.2f} s")
                if time.monotonic() - last_change > self.stall_timeout + 5.0:
                    raise RunError(f"the loop stalled: sim time stuck at {t:.3f} s for {self.stall_timeout + 5:g} s "
                                   f"(logs in {out / 'logs'})" + self._stopped_hint() + self._rejection_hints())
            if self.record:
                spin(1.0)   # let the recorder take in the last messages
        except RunError as exc:
            failure = exc
        finally:
            # {process: exit status} of those that had ended on their own before the stop
            exited = {n: p.p.returncode for n, p in self.procs.items() if not p.alive()}
            codes = self._stop_all()
            ls.close()
        loop_wall = end_info.get("loop_wall_s")     # the plant's own measure of its loop (start to end)
        if not self.record:
            return self._unrecorded_result(end_info, failure, loop_wall, domain)
        bag_state = finalise_bag(bag, t_reached=clock["t"] if clock["t"] >= 0 else None)
        t_reached = clock["t"] if clock["t"] >= 0 else end_info.get("t")
        bag_state, lacking = unacknowledged_state(bag_state, codes, exited, self.drain_timeout,
                                                  lambda n: loop_topics_cover(bag, n, t_reached, self.ns))
        if lacking:
            failure = failure or RunError("the recorder did not take in the whole run before the nodes stopped "
                                          "(a recorder that lagged or was stopped); a longer --drain-timeout "
                                          "gives it more time")
        info.update(end_reason=end_info.get("end_reason") or (f"failed: {failure}" if failure else "unknown"),
                    crashed=bool(end_info.get("crashed")), bag_state=bag_state, bag_truncated=bag_state != "complete",
                    inputs_rejected=self.rejection_summary(), inputs_superseded=self.superseded_summary())
        if bag.is_dir() and not write_json(bag / "vtolft_run.json", info):
            log.warning(f"vtolft: warning: could not write {bag / 'vtolft_run.json'} (disk full?); the bag itself "
                        f"is as stated: {bag_state}")
        self._report_rejections()
        if failure is not None:
            msg = f"{failure}\nbag of what was recorded: {bag} ({bag_state})"
            if isinstance(failure, RunInterrupted):
                raise RunInterrupted(msg, failure.signum)
            raise RunError(msg, exit_code=getattr(failure, "exit_code", 2))
        # the `vtolft sim` summary: the numbers `vtolft analyze` computes from the same bag (the report reuses them)
        from .analysis.analyze import SUMMARY_KEYS, Options, analyze_bag
        self.analysis = analyze_bag(bag, Options(namespace=self.ns))
        summary = {k: self.analysis[0].get(k) for k in SUMMARY_KEYS}
        summary.update(real_time_factor=end_info.get("t", 0.0) / loop_wall if loop_wall else None, mode=self.mode,
                       composed=self.composed, domain_id=domain, inputs_rejected=info["inputs_rejected"],
                       inputs_superseded=info["inputs_superseded"], bag=str(bag))
        if not write_json(out / "summary.json", json_safe(summary)):
            log.warning(f"vtolft: warning: could not write {out / 'summary.json'} (disk full?)")
        return summary

    def _unrecorded_result(self, end_info: dict, failure, loop_wall, domain) -> dict:
        """The result of a run without the recorder: the plant's end report (nothing to analyse)."""
        if failure is not None:
            if isinstance(failure, RunInterrupted):
                raise failure
            raise RunError(str(failure), exit_code=getattr(failure, "exit_code", 2))
        t = end_info.get("t")
        return {"scenario": self.sc.name, "controller": self.controller, "duration_s": t,
                "end_reason": end_info.get("end_reason"), "crashed": end_info.get("crashed") is not None,
                "crash_reason": end_info.get("crashed"), "mode": self.mode, "composed": self.composed,
                "domain_id": domain, "real_time_factor": t / loop_wall if t and loop_wall else None,
                "inputs_rejected": self.rejection_summary(), "inputs_superseded": self.superseded_summary(),
                "bag": None}

    def _check_recorder_running(self, t: float | None = None):
        """End the run if the recorder has been stopped (state T) for :data:`RECORDER_STOPPED_LIMIT_S`,
        before the middleware gives it up and what is published no longer reaches the bag. It is
        continued (SIGCONT) at once, so it takes in what the writers kept and finishes the bag."""
        rec = self.procs.get("recorder")
        if rec is None or not rec.alive() or rec.state() != "T":
            self._recorder_stopped_since = None
            return
        now = time.monotonic()
        if self._recorder_stopped_since is None:
            self._recorder_stopped_since = now
            return
        if now - self._recorder_stopped_since < RECORDER_STOPPED_LIMIT_S:
            return
        with contextlib.suppress(OSError):
            rec.p.send_signal(signal.SIGCONT)
        at = f" at sim time {t:.2f} s" if t is not None and t >= 0 else ""
        raise RunError(f"the recorder (pid {rec.p.pid}) was stopped (SIGSTOP, Ctrl-Z or a debugger) for "
                       f"{RECORDER_STOPPED_LIMIT_S:g} s{at}: the run was ended before the middleware gives it up "
                       "(what is published after that would be lost from the bag); it was continued to "
                       "finish the bag")

    def _check_alive(self, t: float | None = None):
        self._check_recorder_running(t)
        for name, p in self.procs.items():
            if p.alive() or (name == self.plant_proc and p.p.returncode == 0):
                continue
            at = f" at sim time {t:.2f} s" if t is not None and t >= 0 else ""
            if name == "recorder":
                raise RunError(self._died("recorder", f"{_exit_text(p.p.returncode)}{at}: the run was stopped "
                                          "(nothing more could be recorded); its bag is recovered from the "
                                          "completed chunks (what it covers is stated below)"))
            raise RunError(self._died(name, _exit_text(p.p.returncode) + at))

    # -- input rejections reported by the nodes --------------------------------------------------
    def _on_diagnostics(self, msg):
        for st in msg.status:
            if not st.name.startswith("vtolft/"):
                continue
            counts = {}
            for kv in st.values:
                if kv.key.startswith("rejected.") or kv.key == "nonfinite_outputs":
                    try:
                        n = int(kv.value)
                    except ValueError:
                        continue
                    if n:
                        counts[kv.key.partition(".")[2] or kv.key] = n
            node = st.name.partition("/")[2]
            if counts:
                self.rejections[node] = counts
            rep = parse_status((kv.key, kv.value) for kv in st.values)    # superseded.* and flood_periods.* counts
            for key, into in (("superseded", self.superseded), ("flood_periods", self.floods)):
                if key in rep:
                    into.setdefault(node, {}).update(rep[key])
            level = st.level[0] if isinstance(st.level, (bytes, bytearray)) else int(st.level)
            # once the plant ended, the controllers' "odometry stale" that follows is the shutdown, not news
            ended = node == "plant_simulator" and "end_reason" in rep
            quiet = self._plant_ended and not ended
            self._plant_ended = self._plant_ended or ended
            if level < 1 or quiet:
                continue
            now = time.monotonic()
            if ended or now - self._warned.get(node, -math.inf) >= 5.0:
                self._warned[node] = now
                log.warning(f"vtolft: warning: {node}: {st.message}")

    def rejection_summary(self) -> dict:
        return {n: dict(c) for n, c in sorted(self.rejections.items())}

    def superseded_summary(self) -> dict:
        """{node: {topic: {"superseded": n, "flood_periods": m}}}: the fault/wind messages a flood replaced."""
        out: dict = {}
        for src, key in ((self.superseded, "superseded"), (self.floods, "flood_periods")):
            for n, cs in src.items():
                for t, c in cs.items():
                    if c:
                        out.setdefault(n, {}).setdefault(t, {})[key] = c
        return out

    def _stopped_hint(self) -> str:
        """Processes of the run that are stopped (SIGSTOP, Ctrl-Z, a debugger): what a stall waits for."""
        stopped = [n for n, p in self.procs.items() if p.alive() and p.state() in ("T", "t")]
        if not stopped:
            return ""
        return (f"\nstopped process(es): {', '.join(stopped)} (state T: suspended by SIGSTOP, Ctrl-Z or a debugger; "
                "a stopped process takes no messages, so the loop waits for it)")

    def _report_rejections(self):
        if self.rejections:
            parts = [f"{n}: " + ", ".join(f"{t} {c}" for t, c in sorted(cs.items()))
                     for n, cs in sorted(self.rejections.items())]
            log.warning("vtolft: warning: invalid inputs were rejected during the run (the last good values stayed "
                        "in force): " + "; ".join(parts) + f" (details in {self.out / 'logs'})")
        sup = self.superseded_summary()
        if sup:
            parts = [f"{n}: " + ", ".join(f"{t} {v.get('superseded', 0)} superseded"
                                          + (f" ({v['flood_periods']} s of flood)" if v.get("flood_periods") else "")
                                          for t, v in sorted(cs.items())) for n, cs in sorted(sup.items())]
            log.warning("vtolft: warning: fault/wind messages arrived faster than the plant steps; only the latest "
                        "per step was used: " + "; ".join(parts))

    def _rejection_hints(self) -> str:
        """The last input rejection each node logged (a rejected input stalls the lockstep loop)."""
        hints = []
        for name in (*NODES, "loop", DIAG_NODE):
            p = self.procs.get(name)
            if p is None:
                continue
            lines = [ln for ln in p.text().splitlines() if " rejected: " in ln or "replaces the tick" in ln]
            if lines:
                hints.append(f"  {name}: {lines[-1].strip()}")
        if not hints:
            return ""
        return "\ninputs rejected by the nodes (in lockstep a rejected input leaves its tick unserved):\n" + \
            "\n".join(hints)

    def _died(self, name, what) -> str:
        p = self.procs.get(name)
        tail = p.tail() if p else ""
        return f"{name} {what}; last log lines:\n{tail}\n(full log: {p.log if p else '?'})"

    def _stop_all(self) -> dict:
        """SIGINT to the nodes (all at once), then to the recorder once they are gone.

        A stopping node first waits until the recorder acknowledged everything it published (up to
        10 s, see nodes.common.drain_publishers), so a recorder lagging under load loses nothing;
        without a live recorder there is nothing to wait for and the nodes get 3 s.
        """
        rec = self.procs.get("recorder")
        if rec is not None and rec.alive() and rec.state() in ("T", "t"):
            # a stopped recorder acknowledges nothing: the nodes' drain would wait for it in vain
            with contextlib.suppress(OSError):
                rec.p.send_signal(signal.SIGCONT)
        grace = self.drain_timeout + 5.0 if rec is not None and rec.alive() else 3.0
        nodes = [self.procs[n] for n in ("plant_simulator", "position_controller", "attitude_controller", "loop",
                                         DIAG_NODE) if n in self.procs]
        for p in nodes:
            if p.alive():
                with contextlib.suppress(OSError):
                    p.p.send_signal(signal.SIGINT)
        end = time.monotonic() + grace
        codes = {p.name: p.stop(signal.SIGINT, max(0.1, end - time.monotonic())) for p in nodes}
        if rec is not None:
            codes["recorder"] = rec.stop(signal.SIGINT, 15.0)
        return codes


def unacknowledged_state(bag_state: str, codes: dict, exited_before_stop: dict, drain_timeout: float,
                         covered=lambda node: False):
    """The bag's state once the nodes stopped: ``(state, nodes)``; a "complete" bag becomes "incomplete" naming
    the ``nodes`` that stopped before the recorder acknowledged everything they published.

    ``codes`` {process: exit status} after the stop; ``exited_before_stop`` {process: status} of those that had
    ended on their own before it. Such a node exits :data:`NODE_EXIT_NOT_ACKNOWLEDGED` (its drain ran out), or
    is killed (negative status) after the stop's grace while it still waited, unless ``covered(node)`` (the
    bag holds its loop topics up to where the run got: :func:`loop_topics_cover`). A node that had died on its
    own (any other status before the stop) leaves readers the others' drains wait for in vain until its lease
    ends: then a drain that ran out says nothing about the recorder (that run fails anyway, naming the node).
    """
    died = any(c not in (0, NODE_EXIT_NOT_ACKNOWLEDGED) for n, c in exited_before_stop.items() if n != "recorder")
    lacking = [n for n, c in codes.items() if n != "recorder" and c is not None
               and (c == NODE_EXIT_NOT_ACKNOWLEDGED or (c < 0 and n not in exited_before_stop and not covered(n)))]
    if not lacking or bag_state != "complete" or died:
        return bag_state, []
    names = ", ".join(n + (" (killed while it waited)" if codes[n] < 0 else "") for n in lacking)
    return (f"incomplete: {names} stopped before the recorder acknowledged everything they published "
            f"(--drain-timeout {drain_timeout:g} s): the bag lacks their last messages"), lacking


def loop_topics_cover(bag: Path, node: str, t_reached, namespace=DEFAULT_NAMESPACE, tolerance_s: float = 0.5) -> bool:
    """True if the bag holds messages of ``node``'s periodic topics (``loop``: the three nodes') and every one of
    them that has any reaches ``t_reached - tolerance_s`` (log time, s); False if it cannot tell."""
    who = set(NODES) if node == "loop" else {node}
    names = {resolve(t, namespace) for t in ALL_TOPICS if t.publisher in who and "Hz" in t.rate and not t.latched}
    if t_reached is None or not names:
        return False
    last: dict = {}
    try:
        from .bag.reader import BagReader
        rd = BagReader(bag)
        for topic, log_ns, _msg in rd.messages(sorted(names & set(rd.topics)), raw=True):
            last[topic] = max(log_ns, last.get(topic, 0))
    except VtolftError:
        return False
    return bool(last) and all(ns * 1e-9 >= t_reached - tolerance_s for ns in last.values())


def _coverage(bag: Path, t_reached) -> str:
    """'covers sim time 0 to X s (of Y s the run reached: Z s lost)' from a readable bag."""
    try:
        from .bag.reader import BagReader
        rd = BagReader(bag)
        end = rd.end_time_ns
        n = rd.message_count
    except VtolftError:
        return ""
    if end is None:
        return f"{n} messages"
    text = f"{n} messages; covers sim time 0 to {end * 1e-9:.2f} s"
    if t_reached is not None and t_reached > end * 1e-9:
        text += f" (the run had reached {t_reached:.2f} s: the last {t_reached - end * 1e-9:.1f} s of the run are lost)"
    return text


def finalise_bag(bag: Path, t_reached: float | None = None) -> str:
    """Make sure a readable bag exists; returns its state for the messages and ``vtolft_run.json``.

    A bag with ``metadata.yaml`` is complete. Otherwise the recorder did not finish: if the filesystem
    has room, its ``.part`` file is rewritten into a normal bag (``write_metadata_from_mcap``); if not
    (disk full), nothing is written next to it and the ``.part`` file, which is readable as it is, is
    reported as the bag. ``t_reached`` (s) is how far the run got: the state says what the bag covers.
    """
    bag = Path(bag)
    if (bag / "metadata.yaml").is_file():
        return "complete"
    if not bag.exists():
        return "nothing recorded"
    parts = sorted(bag.glob("*.mcap.part"))
    need = sum(p.stat().st_size for p in parts) + 1_000_000     # the copy, its index and the metadata
    free = need
    with contextlib.suppress(OSError):
        free = shutil.disk_usage(bag).free
    if parts and free < need:
        cov = _coverage(bag, t_reached)
        return (f"not rewritten: the filesystem has {free / 1e6:.1f} MB free and the recovery needs "
                f"{need / 1e6:.1f} MB; the recorder's {', '.join(str(p) for p in parts)} is readable as it is "
                f"(vtolft analyze {bag}): {cov or 'no complete chunk'}; free some space and run "
                "vtolft_ros.bag.writer.write_metadata_from_mcap on the bag directory to make it a normal bag")
    try:
        from .bag.writer import write_metadata_from_mcap
        write_metadata_from_mcap(bag)
    except VtolftError as exc:
        cov = _coverage(bag, t_reached)
        return f"recovery failed ({exc}); the .part file is readable as it is: {cov}" if cov else f"unreadable: {exc}"
    cov = _coverage(bag, t_reached)
    return f"recovered, truncated: {cov or 'the messages'} of the completed chunks of a recorder that did not finish"


def write_json(path: Path, data) -> bool:
    """Write JSON atomically (:func:`vtolft_ros.bag.writer.atomic_write_text`); False on failure (disk full)."""
    from .bag.writer import atomic_write_text
    with contextlib.suppress(VtolftError):
        atomic_write_text(path, json.dumps(data, indent=2))
        return True
    return False

"""``mobitasc view DIR [--port N] [--grpc-port N] [--no-serve] [--rrd FILE]``: a run's 3D replay in the browser.

Reads the run's folder (``mobitasc run --out DIR``: its ``rosbag/`` and ``metrics.json``), writes the
replay as a Rerun recording (``DIR/replay.rrd``, :mod:`.replay`) and serves Rerun's web viewer on
``http://127.0.0.1:PORT`` until interrupted, the recording scrubbable on its ``time`` timeline.
``--no-serve`` only writes the file (``rerun DIR/replay.rrd`` opens it in the native viewer).
Needs the ``replay`` extra (``pip install 'mobitasc[replay]'``).
"""

from __future__ import annotations

import dataclasses
import pathlib
import signal
import socket
import subprocess
import sys
import urllib.parse
from typing import Annotated

import tyro

from mobitasc.errors import LogFormatError

__all__ = ["ViewArgs", "main", "viewer_url"]


@dataclasses.dataclass
class ViewArgs:
    """Replay a run in the browser: the robot, the cans, the estimated and true base, the forces and the state."""

    run_dir: Annotated[pathlib.Path, tyro.conf.Positional]
    """The run's folder, as 'mobitasc run --out DIR' writes it (rosbag/, metrics.json)."""
    port: int = 9090
    """The web viewer's HTTP port on 127.0.0.1."""
    grpc_port: int = 9877
    """The port of the gRPC server that hands the recording to the viewer."""
    no_serve: bool = False
    """Only write the .rrd file, serve nothing."""
    rrd: pathlib.Path | None = None
    """Where to write the recording; default DIR/replay.rrd."""


def viewer_url(port: int, grpc_port: int) -> str:
    """The page that opens the served recording."""
    source = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc_port}/relay", safe="")
    return f"http://127.0.0.1:{port}/?url={source}"


def _check_port(name: str, port: int) -> str | None:
    if not 1 <= port <= 65535:
        return f"--{name} {port}: a TCP port is 1 to 65535"
    with socket.socket() as probe:
        try:
            probe.bind(("127.0.0.1", port))
        except OSError as error:
            return f"--{name} {port}: cannot listen on it ({error.strerror}); pick a free port"
    return None


def _rerun_executable() -> pathlib.Path:
    import rerun_cli  # the rerun-sdk wheel's viewer binary, beside its module

    return pathlib.Path(rerun_cli.__file__).with_name("rerun")


def _serve(rrd: pathlib.Path, port: int, grpc_port: int) -> int:
    """The viewer over HTTP and the recording over gRPC, until SIGINT or SIGTERM; the server's exit code."""
    command = [str(_rerun_executable()), "--serve-web", "--bind", "127.0.0.1"]
    command += ["--web-viewer-port", str(port), "--port", str(grpc_port), str(rrd)]
    server = subprocess.Popen(command, stdout=subprocess.DEVNULL)

    def stop(signum, frame):  # end the server with us, whichever signal ends us
        server.terminate()

    previous = signal.signal(signal.SIGTERM, stop)
    print(f"replay at {viewer_url(port, grpc_port)} (Ctrl-C ends it)", flush=True)
    try:
        code = server.wait()
    except KeyboardInterrupt:
        server.terminate()
        code = server.wait()
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0 if code in (0, -signal.SIGTERM) else code


def main(argv: list[str]) -> int:
    args = tyro.cli(ViewArgs, args=argv, prog="mobitasc view")
    problems = []  # the first is reported: the file, then the ports' values, then whether they are free
    if args.rrd is not None and not args.rrd.parent.is_dir():
        problems.append(f"--rrd {args.rrd}: its folder {args.rrd.parent} does not exist")
    if not args.no_serve:
        if args.port == args.grpc_port:
            problems.append(f"--port and --grpc-port are both {args.port}: the viewer and the recording need two ports")
        problems += [p for p in (_check_port("port", args.port), _check_port("grpc-port", args.grpc_port)) if p]
    if problems:
        print(f"mobitasc view: {problems[0]}", file=sys.stderr)
        return 2
    try:
        from mobitasc.experiments.replay import write_recording
    except ImportError as error:
        print(f"mobitasc view: needs the replay extra: pip install 'mobitasc[replay]' ({error})", file=sys.stderr)
        return 2
    from mobitasc.experiments.replay_run import read_run

    try:
        run = read_run(args.run_dir)
    except LogFormatError as error:
        print(f"mobitasc view: {error}", file=sys.stderr)
        return 2
    rrd = write_recording(run, args.rrd or args.run_dir / "replay.rrd")
    print(f"wrote {rrd} ({run.duration:.1f} s of run)", flush=True)
    return 0 if args.no_serve else _serve(rrd, args.port, args.grpc_port)

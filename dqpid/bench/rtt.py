"""Round trip of one lockstep exchange: Zenoh between two processes vs a raw TCP echo.

Zenoh: this process publishes GainCommand(step=i) on `agent/agent0/gains` and waits for the
echo service's StepResult(step=i+1) on `plant/plant0/step`; both ends go through `dqpid.bus`
(BLOCK publishers; each loop waits in its subscription's Zenoh channel through its Inbox and
decodes what it takes), exactly the path the agent and the plant services use. TCP: the same
GainCommand bytes to a raw echo that answers with the StepResult bytes (no codec, no thread
hand-over): the floor. Bare zenoh-python: the same bytes through Zenoh with blocking channel
receives on both ends and no DQPID layer, which separates what Zenoh costs from what the bus
adds.
All are timed with `perf_counter_ns` around send-to-receive, after a warm-up."""

from __future__ import annotations

import os
import queue
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import zenoh

from dqpid import topics
from dqpid.bench import tcp_echo, zenoh_raw_echo
from dqpid.bench.procs import BenchError, log_tail, spawn, stop, wait_lifecycle
from dqpid.bench.samples import AGENT, PLANT, gain_command
from dqpid.bench.stats import percentile
from dqpid.bench.zenoh_echo import NAME as ECHO_NAME
from dqpid.bus import (
    Publisher,
    Subscription,
    free_tcp_port,
    loopback,
    open_session,
    publisher_matched,
    zenoh_config,
)
from dqpid.schemas.messages import Lifecycle, StepResult, encode_message

REPLY_TIMEOUT_S = 5.0


def zenoh_round_trips(n: int, warmup: int, workdir: Path) -> list[float]:
    """n round-trip times in µs through the Zenoh echo service."""
    run = f"bench-rtt-{os.getpid()}"
    hub, own = free_tcp_port(), free_tcp_port()
    log = workdir / "logs" / "zenoh-echo.log"
    with open_session(zenoh_config("peer", [loopback(hub)])) as session, \
            Subscription(session, topics.plant_step(run, PLANT), StepResult, wait=True) as steps, \
            Subscription(session, topics.lifecycle_all(run), Lifecycle) as life, \
            Publisher(session, topics.agent_gains(run, AGENT)) as gains:
        proc = spawn("dqpid.bench.zenoh_echo",
                     ["--run", run, "--id", "echo0", "--listen", loopback(own), "--connect",
                      loopback(hub), "--log-level", "WARNING"], log)
        try:
            wait_lifecycle(life, ECHO_NAME, "ready", proc, log)
            if not gains.wait_matched(10.0):
                raise BenchError(f"the echo never subscribed to GainCommand:\n{log_tail(log)}")
            return _exchange(gains, steps, n, warmup)
        finally:
            stop(proc)


def _exchange(gains: Publisher, steps: Subscription[StepResult], n: int,
              warmup: int) -> list[float]:
    commands = [gain_command(i) for i in range(warmup + n)]
    out = []
    for i, cmd in enumerate(commands):
        t0 = time.perf_counter_ns()
        gains.put(cmd)
        try:
            answer = steps.inbox.get(timeout=REPLY_TIMEOUT_S).message
        except queue.Empty:
            raise BenchError(f"no StepResult for step {i} within {REPLY_TIMEOUT_S} s") from None
        t1 = time.perf_counter_ns()
        if answer.step != i + 1:
            raise BenchError(f"echo answered step {answer.step}, expected {i + 1}")
        if i >= warmup:
            out.append((t1 - t0) / 1e3)
    return out


def zenoh_raw_round_trips(n: int, warmup: int, workdir: Path) -> list[float]:
    """n round-trip times in µs through the bare zenoh-python echo (no DQPID layer)."""
    run = f"bench-rtt-raw-{os.getpid()}"
    hub, own = free_tcp_port(), free_tcp_port()
    key_in, key_out = topics.agent_gains(run, AGENT), topics.plant_step(run, PLANT)
    log = workdir / "logs" / "zenoh-raw-echo.log"
    with open_session(zenoh_config("peer", [loopback(hub)])) as session:
        sub = session.declare_subscriber(key_out, zenoh.handlers.FifoChannel(1024))
        pub = session.declare_publisher(key_in, congestion_control=zenoh.CongestionControl.BLOCK)
        proc = spawn("dqpid.bench.zenoh_raw_echo",
                     ["--listen", loopback(own), "--connect", loopback(hub), "--key-in", key_in,
                      "--key-out", key_out], log)
        try:
            deadline = time.monotonic() + 20.0
            while not publisher_matched(pub):
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise BenchError(f"the raw echo never subscribed:\n{log_tail(log)}")
                time.sleep(0.01)
            data = encode_message(gain_command(0))
            with _alarm(REPLY_TIMEOUT_S * 10, "the raw echo stopped answering"):
                out = []
                for i in range(warmup + n):
                    t0 = time.perf_counter_ns()
                    pub.put(data)
                    sub.recv()  # blocking, no hand-over: the best zenoh-python can do
                    t1 = time.perf_counter_ns()
                    if i >= warmup:
                        out.append((t1 - t0) / 1e3)
                pub.put(zenoh_raw_echo.STOP)
            return out
        finally:
            stop(proc)


@contextmanager
def _alarm(seconds: float, what: str) -> Iterator[None]:
    """Interrupt a blocking Zenoh recv after `seconds` (main thread only; else no guard)."""
    def fire(signum: int, frame: object) -> None:
        raise BenchError(what)

    try:
        previous = signal.signal(signal.SIGALRM, fire)
    except ValueError:  # not the main thread
        yield
        return
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def tcp_round_trips(n: int, warmup: int, workdir: Path) -> list[float]:
    """n round-trip times in µs through the raw TCP echo."""
    log = workdir / "logs" / "tcp-echo.log"
    proc = spawn("dqpid.bench.tcp_echo", [], log, stdout=subprocess.PIPE)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline().strip()
        if not line.isdigit():
            raise BenchError(f"tcp echo did not report its port:\n{log_tail(log)}")
        with socket.create_connection(("127.0.0.1", int(line)), timeout=REPLY_TIMEOUT_S) as sock:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            return _tcp_exchange(sock, n, warmup)
    finally:
        stop(proc)
        if proc.stdout is not None:
            proc.stdout.close()


def _tcp_exchange(sock: socket.socket, n: int, warmup: int) -> list[float]:
    frames = [tcp_echo.frame(encode_message(gain_command(i))) for i in range(warmup + n)]
    buf = bytearray(1 << 16)
    out = []
    for i, data in enumerate(frames):
        t0 = time.perf_counter_ns()
        sock.sendall(data)
        if not tcp_echo.recv_exact(sock, tcp_echo.HEADER.size, buf):
            raise BenchError("tcp echo closed the connection")
        (size,) = tcp_echo.HEADER.unpack_from(buf)
        if not tcp_echo.recv_exact(sock, size, buf):
            raise BenchError("tcp echo closed the connection mid-frame")
        t1 = time.perf_counter_ns()
        if i >= warmup:
            out.append((t1 - t0) / 1e3)
    return out


def bench_rtt(n: int, warmup: int, workdir: Path) -> dict[str, float]:
    """p50/p99 of both, and the ratios of Zenoh to the TCP floor."""
    tcp = tcp_round_trips(n, warmup, workdir)
    raw = zenoh_raw_round_trips(n, warmup, workdir)
    zen = zenoh_round_trips(n, warmup, workdir)
    result = {
        "zenoh_p50_us": percentile(zen, 50), "zenoh_p99_us": percentile(zen, 99),
        "tcp_p50_us": percentile(tcp, 50), "tcp_p99_us": percentile(tcp, 99),
        "zenoh_raw_p50_us": percentile(raw, 50), "zenoh_raw_p99_us": percentile(raw, 99),
        "round_trips": float(n),
    }
    result["p50_ratio"] = result["zenoh_p50_us"] / result["tcp_p50_us"]
    result["p99_ratio"] = result["zenoh_p99_us"] / result["tcp_p99_us"]
    return result

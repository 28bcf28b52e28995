"""The Ray executor: the devices of a Ray cluster's nodes, a device's cells handed out in batches,
each batch a Ray task that asks for its device's resource (ray_resources.py) and yields one
record per cell (a streaming generator), records streamed into the head's database as they are
yielded (a ray.wait loop), a cell whose node or worker was lost submitted again (it lands on
another node advertising the same device), the lost attempts kept in the cell's record.

A batch rather than a task per cell: Ray's scheduling round trip (the resource freed, a lease
granted, the task pushed and its arguments read: 8-16 ms a cell on a loaded 2-core host) is paid
once per batch, and a node measures the cells of a batch back to back, as the local executor
does. A batch is at most BATCH_MAX cells and at most a ROUNDS-th of its device's share of the
cells left per node advertising it, so the cells of a device still spread over every node that
has it, a late node included; a lost
batch loses only the cell it was measuring (measured again, attempt + 1) and hands the rest back.

Everything measured is stored as it arrives, so an interrupted head keeps it and `--resume`
measures only what is missing (the runner skips results.done_keys). Without an address, Ray is
started here with this host's devices as its only node.

On a node, each task measures its cells through a DeviceWorker (the local runner's worker process)
that the Ray worker process keeps between tasks: the device is opened once per Ray worker, not
once per cell. This module is imported only for `--executor ray`: the rest needs no ray."""

from __future__ import annotations

import logging
import os
import socket
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import ray
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from gpgpu import workloads
from gpgpu.errors import GpgpuError
from gpgpu.harness import ceiling_cache, runner
from gpgpu.harness.executors.groups import check_mode, physical_units
from gpgpu.harness.executors.local import skip_or_cached
from gpgpu.harness.executors.ray_resources import (DEVICE_PREFIX, advertises, device_class, node_resources,
                                                    task_resources)
from gpgpu.harness.executors.sink import CellSink, note_execution
from gpgpu.workloads.spec import Cell

MAX_ATTEMPTS = 3  # a cell whose node dies this often is stored as failed
BATCH_MAX = 16  # the most cells of one device in one task
ROUNDS = 4  # a device's cells go out in at least this many batches per node, so a node that is
# late (slower, or its first batch placed elsewhere) still gets some, and none holds a long tail
WAIT_S = 1.0  # the longest ray.wait: between waits the head looks for devices no live node has


# ---- on the nodes ---------------------------------------------------------------------------
_WORKERS: dict[str, tuple[str, runner.DeviceWorker]] = {}  # slug -> (its options, its worker)


@ray.remote(num_cpus=0, max_retries=0)
def discover_here() -> dict[str, Any]:
    from gpgpu import plugins

    plugins.load()
    return runner.discover()


@ray.remote(num_cpus=0, max_retries=0, num_returns="streaming")  # the head submits again, keeping the lost attempt
def measure_here(slug: str, cells: list, worker_options: dict, timeout_s: float):
    """Measure a batch of one device's cells ([workload, variant, params] each) in order, yielding
    each record as soon as it is measured."""
    worker = _worker_for(slug, worker_options)
    node = {"host": socket.gethostname(), "node_id": ray.get_runtime_context().get_node_id(), "pid": os.getpid()}
    for workload, variant, params in cells:
        cell = Cell(workload, variant, slug, tuple(tuple(kv) for kv in params))
        started = time.time()
        record = runner._measure_cell(worker, cell, timeout_s)
        record["node"] = {**node, "started_at": started, "ended_at": time.time()}
        yield record


def _worker_for(slug: str, worker_options: dict) -> runner.DeviceWorker:
    """This Ray worker's DeviceWorker for the device, kept for the next cell (a new run's seed or
    settings start a fresh one)."""
    key = repr(sorted(worker_options.items()))
    held = _WORKERS.get(slug)
    if held is not None and held[0] == key:
        return held[1]
    if held is not None:
        held[1].stop()
    worker = runner.DeviceWorker(slug, worker_options)
    _WORKERS[slug] = (key, worker)
    return worker


# ---- on the head ----------------------------------------------------------------------------
@dataclass
class Flight:
    """One cell to measure: which attempt it is, what the earlier ones were lost to."""

    slug: str
    cell: Cell
    attempt: int = 1
    lost: list[str] = field(default_factory=list)


@dataclass
class Batch:
    """One submitted task: a device's cells, those not landed yet first in line."""

    slug: str
    flights: deque
    size: int = 0
    submitted: float = 0.0


class RayExecutor:
    name = "ray"

    def __init__(self, address: str | None, parallel: str = "auto"):
        self.address, self.parallel = address, check_mode(parallel)
        self._connected_here = False
        self._local_found: dict[str, Any] | None = None
        self._nodes: dict[str, dict[str, Any]] = {}  # node id -> {"host", "devices": [slug]}

    # connecting and finding the devices
    def _connect(self) -> None:
        if ray.is_initialized():  # a caller (a test, a notebook) connected already
            return
        quiet = {"logging_level": logging.WARNING, "log_to_driver": False, "include_dashboard": False}
        try:
            if self.address:
                ray.init(address=self.address, **quiet)
            else:  # a Ray of this host alone, advertising its devices
                self._local_found = runner.discover()
                ray.init(resources=node_resources(runner.available_devices(self._local_found)), **quiet)
        except Exception as exc:  # noqa: BLE001 - Ray's own error, on one line
            raise GpgpuError(f"cannot start or reach Ray at {self.address or 'this host'}: "
                             f"{type(exc).__name__}: {exc}".splitlines()[0]) from None
        self._connected_here = True

    def close(self) -> None:
        if self._connected_here and ray.is_initialized():
            ray.shutdown()
        self._connected_here = False

    def discover(self) -> dict[str, Any]:
        """Every live node's devices that the node advertises, merged by slug."""
        self._connect()
        nodes = [n for n in ray.nodes() if n.get("Alive") and _gpgpu_resources(n)]
        if not nodes:
            raise GpgpuError(f"no node of the Ray cluster at {self.address or 'this host'} advertises a gpgpu "
                             "device: start each with `gpgpu ray-node` (or ray start --resources from it)")
        if self._local_found is not None and len(nodes) == 1:
            answers = {nodes[0]["NodeID"]: self._local_found}
        else:
            refs = {n["NodeID"]: discover_here.options(scheduling_strategy=NodeAffinitySchedulingStrategy(
                n["NodeID"], soft=False)).remote() for n in nodes}
            answers = dict(zip(refs, ray.get(list(refs.values()))))
        return self._merge_found(nodes, answers)

    def _merge_found(self, nodes: list[dict], answers: dict[str, dict]) -> dict[str, Any]:
        merged: dict[str, Any] = {}
        by_slug: dict[str, dict[str, Any]] = {}
        for node in nodes:
            found = answers[node["NodeID"]]
            host = node.get("NodeManagerHostname") or node.get("NodeManagerAddress")
            self._nodes[node["NodeID"]] = {"host": host, "devices": []}
            for backend, entry in found.items():
                into = merged.setdefault(backend, {"reason": entry["reason"], "devices": []})
                if entry["reason"] is None:
                    into["reason"] = None  # available on one node is available
                for info in entry["devices"]:
                    if _gpgpu_resources(node).get(DEVICE_PREFIX + device_class(info)):
                        self._add_device(by_slug, into, info, node["NodeID"], host)
        return merged

    def _add_device(self, by_slug: dict, into: dict, info: dict, node_id: str, host: str) -> None:
        seen = by_slug.get(info["slug"])
        if seen is not None and device_class(seen) != device_class(info):
            raise GpgpuError(f"nodes hold different devices named {info['slug']} ({seen['name']} on "
                             f"{seen['ray_nodes'][0]['host']}, {info['name']} on {host}): run each kind of "
                             "machine as its own run and join them with `gpgpu merge`")
        if seen is None:
            seen = by_slug[info["slug"]] = {**info, "ray_nodes": []}
            into["devices"].append(seen)
        seen["ray_nodes"].append({"node_id": node_id, "host": host})
        self._nodes[node_id]["devices"].append(info["slug"])

    # measuring
    def measure(self, todo: dict[str, list[Cell]], skips: dict[str, str], options, devices: list[dict[str, Any]],
                sink: CellSink) -> bool:
        """Submit, wait, store, until every cell landed or its device has no live node left; True
        when every cell was measured."""
        run = _RayRun(self, todo, skips, options, devices, sink)
        note_execution(sink.results, sink.run_id, {"executor": self.name, "address": self.address,
                                                   "parallel": self.parallel, "nodes": list(self._nodes.values())})
        try:
            return run.until_done()
        except BaseException:  # Ctrl-C or a failed write: what was stored stays; the rest is cancelled
            run.cancel_all()
            raise


class _RayRun:
    """One pass of the ray.wait loop over a run's cells."""

    def __init__(self, executor: RayExecutor, todo, skips, options, devices, sink: CellSink):
        self.executor, self.skips, self.options, self.sink = executor, skips, options, sink
        infos = {d["slug"]: d for d in devices if todo.get(d["slug"])}
        units = physical_units(list(infos.values()))
        self.infos = infos
        self.wanted = {slug: task_resources(info, units[slug], executor.parallel) for slug, info in infos.items()}
        self.queues = {slug: deque(Flight(slug, c) for c in todo[slug]) for slug in infos}
        self.cached = {slug: {} if options.fresh_ceilings else runner._cached_ceilings(info["fingerprint"], todo[slug])
                       for slug, info in infos.items()}
        self.ceilings_left = {slug: {c.key() for c in todo[slug] if c.workload == workloads.CEILING
                                     and skip_or_cached(c, skips, self.cached[slug]) is None} for slug in infos}
        self.measured_ceilings: dict[str, dict[str, dict]] = {slug: {} for slug in infos}
        self.in_flight: dict[Any, Batch] = {}  # a task's ObjectRefGenerator -> its batch
        self.abandoned: set[str] = set()
        self.worker_options = {"seed": options.seed, "measure": options.measure, "kernel_dir": options.kernel_dir}
        self.alive: list[dict] | None = None  # the live nodes, asked of Ray again only when they may have changed

    def live_nodes(self) -> list[dict]:
        """ray.nodes() is a round trip to the cluster's control store: asked once, then again
        after a task was lost with its node or a wait timed out (a node may have come or gone)."""
        if self.alive is None:
            self.alive = [n for n in ray.nodes() if n.get("Alive")]
        return self.alive

    def until_done(self) -> bool:
        while True:
            self._submit_what_fits()
            if not self.in_flight:
                return not self.abandoned
            ready, _ = ray.wait(list(self.in_flight), num_returns=1, timeout=WAIT_S)
            for gen in ready:
                self._land(gen)
            if not ready:
                self.alive = None
                self._abandon_devices_without_nodes()

    def _nodes_for(self, slug: str, alive: list[dict]) -> int:
        return sum(1 for n in alive if advertises(n["Resources"], self.wanted[slug]))

    def _window(self, slug: str, alive: list[dict]) -> int:
        """Batches of a device in flight at once: one per live node that can run them (`none`: one in all)."""
        if self.executor.parallel == "none":
            return 0 if self.in_flight else 1
        mine = sum(1 for b in self.in_flight.values() if b.slug == slug)
        return self._nodes_for(slug, alive) - mine

    def _submit_what_fits(self) -> None:
        alive = self.live_nodes()
        for slug, waiting in self.queues.items():
            room = self._window(slug, alive)
            while waiting and room > 0:
                # the device's share of what is left per node, so every node that has it gets some
                size = min(BATCH_MAX, -(-len(waiting) // (ROUNDS * max(1, self._nodes_for(slug, alive)))))
                batch = Batch(slug, deque())
                while waiting and len(batch.flights) < size:
                    flight = waiting.popleft()
                    record = skip_or_cached(flight.cell, self.skips, self.cached[slug])
                    if record is not None:
                        self.sink.store(flight.cell, record)
                    else:
                        batch.flights.append(flight)
                if batch.flights:
                    self._submit(batch)
                    room -= 1

    def _submit(self, batch: Batch) -> None:
        batch.submitted, batch.size = time.perf_counter(), len(batch.flights)
        cells = [[f.cell.workload, f.cell.variant, [list(kv) for kv in f.cell.params]] for f in batch.flights]
        gen = measure_here.options(resources=self.wanted[batch.slug]).remote(
            batch.slug, cells, self.worker_options, self.options.timeout_s)
        self.in_flight[gen] = batch

    def _land(self, gen) -> None:
        """The batch's next record (its first cell's), or how the batch ended."""
        batch = self.in_flight[gen]
        try:
            ref = next(gen)
        except StopIteration:  # every cell landed (any left over would go back: none should be)
            self._hand_back(gen, batch)
            return
        flight = batch.flights.popleft()
        try:
            record = ray.get(ref)
        except ray.exceptions.RayTaskError as exc:  # the task itself raised: a bug, not a lost node
            record = {"status": "failed", "reason": f"the Ray task failed: {str(exc).splitlines()[0]}"[:400]}
            self._hand_back(gen, batch)
        except ray.exceptions.RayError as exc:  # its worker or node was lost: run it again elsewhere
            self.alive = None
            self._hand_back(gen, batch)
            flight.lost.append(f"{type(exc).__name__}: {str(exc).splitlines()[0]}"[:300])
            if flight.attempt < MAX_ATTEMPTS:
                flight.attempt += 1
                self.queues[batch.slug].appendleft(flight)
                return
            record = {"status": "failed", "reason": f"lost with its node or worker {MAX_ATTEMPTS} times: "
                                                    f"{flight.lost[-1]}"}
        self._store(flight, record, batch)

    def _hand_back(self, gen, batch: Batch) -> None:
        """The batch's task ended before its last cell: the cells it never began go back to the front
        of their device's queue, as they were (only the cell it was measuring was lost)."""
        del self.in_flight[gen]
        self.queues[batch.slug].extendleft(reversed(batch.flights))
        batch.flights.clear()

    def _store(self, flight: Flight, record: dict[str, Any], batch: Batch) -> None:
        node = record.pop("node", {})
        # head_latency_s: from the submission of the cell's batch to its record landing here
        record["executor"] = {"name": "ray", **node, "attempt": flight.attempt, "lost": flight.lost,
                              "batch_size": batch.size,
                              "head_latency_s": round(time.perf_counter() - batch.submitted, 4)}
        self.sink.store(flight.cell, record)
        if flight.cell.workload == workloads.CEILING:
            self._keep_ceiling(flight.slug, flight.cell.key(), record)

    def _keep_ceiling(self, slug: str, key: str, record: dict[str, Any]) -> None:
        """Cache a device's ceilings on the head once every one of them landed (any order)."""
        self.measured_ceilings[slug][key] = record
        self.ceilings_left[slug].discard(key)
        if not self.ceilings_left[slug]:
            ceiling_cache.store(self.infos[slug]["fingerprint"], self.measured_ceilings[slug])

    def _abandon_devices_without_nodes(self) -> None:
        """A device no live node advertises any more cannot finish here: its cells stay unmeasured
        (the run is interrupted; --resume finishes it once a node with the device is back)."""
        alive = self.live_nodes()
        for slug, wanted in self.wanted.items():
            if slug in self.abandoned or any(advertises(n["Resources"], wanted) for n in alive):
                continue
            self.abandoned.add(slug)
            self.queues[slug].clear()
            for gen, batch in list(self.in_flight.items()):
                if batch.slug == slug:
                    ray.cancel(gen, force=True)
                    del self.in_flight[gen]

    def cancel_all(self) -> None:
        for gen in list(self.in_flight):
            try:
                ray.cancel(gen, force=True)
            except Exception:  # noqa: BLE001 - a task that just finished cannot be cancelled
                pass
        self.in_flight.clear()


def _gpgpu_resources(node: dict[str, Any]) -> dict[str, float]:
    return {k: v for k, v in (node.get("Resources") or {}).items() if k.startswith(DEVICE_PREFIX)}

"""Launch geometry shared by every language, so the three implementations do the same work."""

from __future__ import annotations

import math
from dataclasses import dataclass

from gpgpu.errors import Skip
from gpgpu.workloads.spec import Cell, Traffic

OP_CODE = {"sum": 0, "min": 1, "max": 2, "dot": 3}
ACCUMULATORS = 4  # independent accumulators in the coarsened loop (kernels define the same)


@dataclass(frozen=True)
class Plan:
    """Work-groups of pass 1, partials it writes, and what the check and traffic model need."""

    local_size: int
    groups: int  # work-groups of pass 1
    items_per_thread: int
    partials: int  # values pass 1 writes (0 when it finishes with atomics)
    serial_chain: int  # longest chain of dependent additions (sum tolerance)
    own_traffic: Traffic

    @property
    def global_size(self) -> int:
        return self.groups * self.local_size

    def launch_shape(self) -> dict:
        """What the results keep about the launch."""
        return {"global_size": self.global_size, "local_size": self.local_size, "groups": self.groups,
                "partials": self.partials}


def plan(cell: Cell) -> Plan:
    p = cell.p
    n, variant = p["n"], cell.variant
    ls = p.get("local_size", 1)
    vectors = 2 if p["op"] == "dot" else 1
    read = 4 * n * vectors
    if variant == "atomic":
        groups = math.ceil(n / ls)
        # every element is one atomic read-modify-write of the same word
        return Plan(ls, groups, 1, 0, n, Traffic(read + 8 * n, 4))
    if variant == "tree-local":
        groups = math.ceil(n / (2 * ls))
        return _two_pass(ls, groups, 1, 2, read)
    ipt = p["items_per_thread"]
    if variant == "compensated":  # one (sum, error) pair per work-item, folded by one group
        groups = max(1, math.ceil(math.ceil(n / ipt) / ls))
        pairs = groups * ls
        chain = ipt + math.ceil(pairs / ls) + math.ceil(math.log2(max(ls, 2)))
        return Plan(ls, groups, ipt, pairs, chain, Traffic(read + 16 * pairs, 4))
    elements = n // vector_width(cell) if variant in ("vec4", "private") else n
    tail = n - elements * vector_width(cell) if variant in ("vec4", "private") else 0  # work-item 0 adds these
    if variant == "private":
        groups = max(1, math.ceil(math.ceil(elements / ipt) / ls))  # one group at least: it adds the tail
        # four vector accumulators: each lane chain is ipt / 4 long; every work-item writes
        pl = _two_pass(ls, groups * ls, ipt, math.ceil(ipt / 4) + 4 + vector_width(cell) + tail, read)
        return Plan(ls, groups, ipt, pl.partials, pl.serial_chain, pl.own_traffic)
    groups = max(1, math.ceil(math.ceil(elements / ipt) / ls))  # one group at least: it adds the tail
    per_thread_chain = ipt + tail if variant == "vec4" else math.ceil(ipt / ACCUMULATORS) + ACCUMULATORS
    if variant == "subgroup":
        per_thread_chain = ipt
    if p.get("finish") == "atomic":
        return Plan(ls, groups, ipt, 0, per_thread_chain + groups, Traffic(read + 8 * groups, 4))
    return _two_pass(ls, groups, ipt, per_thread_chain, read)


def _two_pass(ls: int, groups: int, ipt: int, per_thread_chain: int, read: int) -> Plan:
    second_chain = math.ceil(groups / ls)
    own = Traffic(read + 4 * groups * 2, 4)  # partials written by pass 1 and read by pass 2
    return Plan(ls, groups, ipt, groups, per_thread_chain + second_chain, own)


def vector_width(cell: Cell) -> int:
    """Floats per load: 4 for vec4, the vector_width axis for private, 1 otherwise."""
    if cell.variant == "vec4":
        return 4
    return cell.p.get("vector_width", 1) if cell.variant == "private" else 1


def require_vector_width(cell: Cell, supported: tuple[int, ...], reason: str) -> None:
    width = cell.p.get("vector_width")
    if cell.variant == "private" and width not in supported:
        raise Skip(f"vector_width={width}: {reason}")



def defines(cell: Cell, pl: Plan, use_subgroups: int = 0) -> dict[str, int]:
    p = cell.p
    return {
        "OP": OP_CODE[p["op"]],
        "LOCAL_SIZE": pl.local_size,
        "ITEMS_PER_THREAD": pl.items_per_thread,
        "ACCESS_CONTIGUOUS": int(p.get("access") == "contiguous"),
        "FINISH_ATOMIC": int(p.get("finish") == "atomic"),
        "USE_SUBGROUPS": int(use_subgroups),
        "VECTOR_WIDTH": vector_width(cell) if cell.variant == "private" else 4,
    }


def require_compensable(cell: Cell) -> None:
    """The compensated variant sums: min and max are exact already, and a dot product's own
    rounding of each product would need TwoProduct, which it does not do."""
    if cell.variant == "compensated" and cell.p["op"] != "sum":
        raise Skip(f"compensated sums only (op={cell.p['op']}: min and max are exact, a dot product's "
                   "products would need TwoProduct)")

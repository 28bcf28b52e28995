"""Launch geometry every softmax kernel shares, so the three languages do the same work: who owns a
row, how many work-groups cover the matrix, the chains the check allows, each variant's own traffic
and the loop trips one invocation makes (llvmpipe's loop limit)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from gpgpu.workloads.spec import Cell, Traffic

GROUP, ITEM = "group", "item"
OPENCL_EXP_ULPS = 3  # OpenCL's exp, full profile (not native_exp)
GLSL_EXP_ULPS, GLSL_EXP_ULPS_PER_ARG = 3, 2  # the GLSL spec: (3 + 2|x|) ulp


@dataclass(frozen=True)
class Plan:
    rows: int
    cols: int
    local_size: int
    mapping: str
    online: bool
    tree_top: int  # the smallest power of two >= local_size: the merge tree's width
    serial_chain: int  # longest chain of additions in a row's sum
    rescale_chain: int  # longest chain of rescales d exp(m_old - m_new) a term passes (online)
    own_traffic: Traffic

    @property
    def groups(self) -> int:
        """A work-group per row (group), or per local_size rows (item)."""
        return self.rows if self.mapping == GROUP else math.ceil(self.rows / self.local_size)

    @property
    def global_size(self) -> int:
        return self.groups * self.local_size

    @property
    def items(self) -> int:
        """Elements of a row one work-item folds."""
        return math.ceil(self.cols / self.local_size) if self.mapping == GROUP else self.cols

    @property
    def loop_trips(self) -> int:
        """Loop iterations one invocation runs: the passes over its share of the row, plus the merge
        trees' levels for a group."""
        passes = 2 if self.online else 3
        trees = 0 if self.mapping == ITEM else (1 if self.online else 2) * tree_levels(self.tree_top)
        return passes * self.items + trees

    def launch_shape(self) -> dict:
        return {"groups": self.groups, "local_size": self.local_size, "mapping": self.mapping,
                "items_per_work_item": self.items, "passes": 2 if self.online else 3}

    def check_context(self, exp_ulps: float, exp_ulps_per_arg: float = 0) -> dict:
        return {"serial_chain": self.serial_chain, "rescale_chain": self.rescale_chain,
                "exp_ulps": exp_ulps, "exp_ulps_per_arg": exp_ulps_per_arg}


def plan(cell: Cell) -> Plan:
    p = cell.p
    rows, cols, ls, mapping = p["rows"], p["cols"], p["local_size"], p["mapping"]
    online = cell.variant == "online"
    top = 1 << max(0, (ls - 1).bit_length())
    items = math.ceil(cols / ls) if mapping == GROUP else cols
    levels = tree_levels(top) if mapping == GROUP else 0
    rescales = items + levels if online else 0
    return Plan(rows, cols, ls, mapping, online, top, items + levels, rescales, own_traffic(rows, cols, online))


def tree_levels(width: int) -> int:
    return math.ceil(math.log2(max(width, 1)))


def own_traffic(rows: int, cols: int, online: bool) -> Traffic:
    """The row is read in every pass over it (three times, or twice online) and written once."""
    elements = rows * cols
    passes = 2 if online else 3
    return Traffic(4 * passes * elements, 4 * elements, 5 * elements, kind="copy")


def defines(pl: Plan) -> dict[str, int]:
    return {"LOCAL_SIZE": pl.local_size, "TREE_TOP": pl.tree_top, "ONLINE": int(pl.online),
            "ROW_PER_GROUP": int(pl.mapping == GROUP)}


def local_bytes(pl: Plan, two_arrays: bool = False) -> int:
    """The merge tree's scratch: one float (max, sum) or two (online pairs) per work-item;
    `two_arrays`: the max and the sum tree each with its own (softmax.comp's three-pass)."""
    if pl.mapping == ITEM:
        return 0
    return 4 * pl.local_size * (2 if pl.online or two_arrays else 1)

// Exclusive prefix sum (scan) of float32 or uint32 values.
// Injected: DATA_UINT (0 float, 1 uint), LOCAL_SIZE (a power of two), ITEMS (elements per
// work-item of a block), BLOCK_ELEMENTS (LOCAL_SIZE x ITEMS), USE_SUBGROUPS (0 local-memory tree, 1 cl_khr_subgroups, 2 NVIDIA
// inline-PTX warp shuffles).
// A block is LOCAL_SIZE * ITEMS consecutive elements. Kernels:
//   scan_blocks        a block's exclusive scan, its total to sums[block]     (blelloch / subgroup)
//   add_offsets        adds offsets[block] to every element of its block       (pass 3)
//   chunk_sums         each work-item's sum of its contiguous chunk            (chunked, pass 1)
//   scan_chunks        each work-item scans its chunk from offsets[item]        (chunked, pass 3)
//   scan_lookback      one pass: block scan, then decoupled look-back over the blocks before it
#if DATA_UINT
typedef uint T;
#define ZERO 0u
#else
typedef float T;
#define ZERO 0.0f
#endif
#define BLOCK BLOCK_ELEMENTS
// local-memory padding: one word every 32, so a stride-ITEMS walk does not hit one bank
#define PAD(i) ((i) + ((i) >> 5))
#define TILE_WORDS PAD(BLOCK)

#if USE_SUBGROUPS == 1
#pragma OPENCL EXTENSION cl_khr_subgroups : enable
#endif

// ---- the scan of one work-group's LOCAL_SIZE values ------------------------------------------
// Returns the exclusive prefix of `value` among the group's work-items; the group's total lands
// in *total (local). `s` holds LOCAL_SIZE values.
#if USE_SUBGROUPS == 0
inline T group_exclusive(T value, __local T* s, __local T* total, uint lid) {
    s[lid] = value;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint d = 1; d < LOCAL_SIZE; d <<= 1) {  // Blelloch up-sweep
        uint i = (lid + 1) * 2 * d - 1;
        if (i < LOCAL_SIZE) s[i] += s[i - d];
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (lid == 0) {
        *total = s[LOCAL_SIZE - 1];
        s[LOCAL_SIZE - 1] = ZERO;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint d = LOCAL_SIZE >> 1; d >= 1; d >>= 1) {  // down-sweep
        uint i = (lid + 1) * 2 * d - 1;
        if (i < LOCAL_SIZE) {
            T left = s[i - d];
            s[i - d] = s[i];
            s[i] += left;
        }
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    T mine = s[lid];
    barrier(CLK_LOCAL_MEM_FENCE);
    return mine;
}
#else
#if USE_SUBGROUPS == 1
#define SG_INCLUSIVE(v) sub_group_scan_inclusive_add(v)
#define SG_LANE() get_sub_group_local_id()
#define SG_ID() get_sub_group_id()
#define SG_SIZE() get_sub_group_size()
#else
// NVIDIA's OpenCL has no cl_khr_subgroups: warp shuffles through inline PTX (NVIDIA only).
inline uint shuffle_up(uint value, uint delta) {
    uint out;
    asm volatile("shfl.sync.up.b32 %0, %1, %2, 0, 0xffffffff;" : "=r"(out) : "r"(value), "r"(delta));
    return out;
}
inline T SG_INCLUSIVE(T value) {
    uint lane = get_local_id(0) & 31u;
    for (uint d = 1; d < 32; d <<= 1) {
#if DATA_UINT
        T other = shuffle_up(value, d);
#else
        T other = as_float(shuffle_up(as_uint(value), d));
#endif
        if (lane >= d) value += other;
    }
    return value;
}
#define SG_LANE() (get_local_id(0) & 31u)
#define SG_ID() (get_local_id(0) >> 5)
#define SG_SIZE() 32u
#endif
inline T group_exclusive(T value, __local T* s, __local T* total, uint lid) {
    T inclusive = SG_INCLUSIVE(value);
    uint lane = SG_LANE(), sg = SG_ID(), width = SG_SIZE();
    uint groups = (LOCAL_SIZE + width - 1) / width;
    if (lane == width - 1 || lid == LOCAL_SIZE - 1) s[sg] = inclusive;  // each subgroup's total
    barrier(CLK_LOCAL_MEM_FENCE);
    if (sg == 0) {  // the first subgroup scans the totals (at most one per lane)
        T t = lane < groups ? s[lane] : ZERO;
        T scanned = SG_INCLUSIVE(t);
        if (lane < groups) s[lane] = scanned - t;
        if (lane == groups - 1) *total = scanned;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    T mine = s[sg] + inclusive - value;
    barrier(CLK_LOCAL_MEM_FENCE);
    return mine;
}
#endif

// ---- a block's scan through local memory ----------------------------------------------------
// Stage the block (coalesced loads), scan each work-item's ITEMS consecutive values in place,
// then the work-items' totals across the group. Returns this work-item's exclusive prefix within
// the block (the tile holds each element's prefix within its work-item); *total gets the block's.
inline T tile_scan(const __global T* x, uint n, uint base, __local T* tile, __local T* s,
                   __local T* total, uint lid) {
    for (uint k = 0; k < ITEMS; ++k) {
        uint i = k * LOCAL_SIZE + lid;
        tile[PAD(i)] = base + i < n ? x[base + i] : ZERO;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    T run = ZERO;
    for (uint k = 0; k < ITEMS; ++k) {
        uint i = lid * ITEMS + k;
        T v = tile[PAD(i)];
        tile[PAD(i)] = run;
        run += v;
    }
    return group_exclusive(run, s, total, lid);
}

// Add the work-item's prefix to its elements and write the block back (coalesced stores).
inline void tile_store(__global T* out, uint n, uint base, __local T* tile, T prefix, uint lid) {
    for (uint k = 0; k < ITEMS; ++k) {
        uint i = lid * ITEMS + k;
        tile[PAD(i)] += prefix;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint k = 0; k < ITEMS; ++k) {
        uint i = k * LOCAL_SIZE + lid;
        if (base + i < n) out[base + i] = tile[PAD(i)];
    }
}

__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void scan_blocks(const __global T* x, __global T* out, __global T* sums, const uint n) {
    __local T tile[TILE_WORDS];
    __local T s[LOCAL_SIZE];
    __local T total;
    uint lid = get_local_id(0), base = get_group_id(0) * BLOCK;
    T prefix = tile_scan(x, n, base, tile, s, &total, lid);
    tile_store(out, n, base, tile, prefix, lid);
    if (lid == 0) sums[get_group_id(0)] = total;
}

__kernel void add_offsets(__global T* out, const __global T* offsets, const uint n) {
    uint i = get_global_id(0);
    if (i < n) out[i] += offsets[i / BLOCK];
}

// ---- chunked: one contiguous chunk of ITEMS per work-item, no local memory -------------------
__kernel void chunk_sums(const __global T* x, __global T* sums, const uint n) {
    uint item = get_global_id(0);
    uint base = item * ITEMS;
    if (base >= n) return;  // past the last chunk (the grid is whole work-groups)
    T acc = ZERO;
    for (uint k = 0; k < ITEMS; ++k) {
        if (base + k < n) acc += x[base + k];
    }
    sums[item] = acc;
}

__kernel void scan_chunks(const __global T* x, __global T* out, const __global T* offsets, const uint n) {
    uint item = get_global_id(0);
    uint base = item * ITEMS;
    if (base >= n) return;
    T run = offsets[item];
    for (uint k = 0; k < ITEMS; ++k) {
        if (base + k < n) {
            T v = x[base + k];
            out[base + k] = run;
            run += v;
        }
    }
}

// ---- decoupled look-back (Merrill & Garland 2016): one pass ----------------------------------
// Blocks take their index from an atomic counter (state[0]), so a block only ever waits on blocks
// that have already started. Each publishes its aggregate (flag 1 in state[1 + block]) as soon as
// its own scan is done, then its inclusive prefix (flag 2) once it knows its exclusive one, found
// by walking back over the published values until an inclusive prefix. Aggregates and prefixes
// live in arrays of their own, each written once before its flag with a device fence between;
// readers take the flag atomically, fence, then read through a volatile pointer (NVIDIA: past
// L1). The host clears `state` before every launch, as part of the timed scan.
#define FLAG_AGGREGATE 1u
#define FLAG_PREFIX 2u
// The fence between a value and its flag must order them for every other work-group on the
// device. OpenCL 1.2's mem_fence promises that within one work-item only, and NVIDIA compiles it
// to a block-scope membar.cta: on the H100 the look-back then read values older than their flags
// (every 2^20 scan wrong). NVIDIA gets PTX's device-scope membar.gl.
#if NV_DEVICE_FENCE
#define DEVICE_FENCE() asm volatile("membar.gl;" ::: "memory")
#else
#define DEVICE_FENCE() mem_fence(CLK_GLOBAL_MEM_FENCE)
#endif

inline T look_back(uint block, T aggregate, volatile __global uint* state, volatile __global T* aggregates,
                   volatile __global T* prefixes) {
    volatile __global uint* flags = state + 1;
    if (block == 0) {
        prefixes[0] = aggregate;
        DEVICE_FENCE();
        atomic_xchg(&flags[0], FLAG_PREFIX);
        return ZERO;
    }
    aggregates[block] = aggregate;
    DEVICE_FENCE();
    atomic_xchg(&flags[block], FLAG_AGGREGATE);
    T before = ZERO;
    uint j = block - 1;
    for (;;) {
        uint flag = atomic_or(&flags[j], 0u);
        if (flag == 0u) continue;  // that block has started but not published: wait for it
        DEVICE_FENCE();
        if (flag == FLAG_PREFIX) {
            before += prefixes[j];
            break;
        }
        before += aggregates[j];
        --j;
    }
    prefixes[block] = before + aggregate;
    DEVICE_FENCE();
    atomic_xchg(&flags[block], FLAG_PREFIX);
    return before;
}

__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void scan_lookback(const __global T* x, __global T* out, volatile __global uint* state,
                   volatile __global T* aggregates, volatile __global T* prefixes, const uint n) {
    __local T tile[TILE_WORDS];
    __local T s[LOCAL_SIZE];
    __local T total;
    __local uint block_id;
    __local T exclusive;
    uint lid = get_local_id(0);
    if (lid == 0) block_id = atomic_inc(&state[0]);
    barrier(CLK_LOCAL_MEM_FENCE);
    uint block = block_id, base = block * BLOCK;
    // the block's own scan first: its aggregate is what the blocks after it are waiting for
    T prefix = tile_scan(x, n, base, tile, s, &total, lid);
    if (lid == 0) exclusive = look_back(block, total, state, aggregates, prefixes);
    barrier(CLK_LOCAL_MEM_FENCE);
    tile_store(out, n, base, tile, prefix + exclusive, lid);
}

#version 430
// Exclusive prefix sum (scan): the GLSL twin of scan.cl.
// Injected after #version: DATA_UINT (0 float, 1 uint), LOCAL_SIZE (a power of two), ITEMS,
// BLOCK_ELEMENTS (LOCAL_SIZE x ITEMS of the scan: add_offsets runs with a local size of its own),
// USE_SUBGROUPS (0 shared-memory tree, 1 GL_KHR_shader_subgroup_arithmetic), and one entry:
// KERNEL_SCAN_BLOCKS, KERNEL_ADD_OFFSETS, KERNEL_CHUNK_SUMS, KERNEL_SCAN_CHUNKS, KERNEL_LOOKBACK.
// Uniforms: n (values at this level) and group_count (work-groups: the host folds them into a
// 2-D dispatch, see flat_group()).
// Bindings: 0 input, 1 output, 2 sums (scan_blocks, chunk_sums) or offsets (add_offsets,
// scan_chunks), 3 state (look-back: counter, then one flag per block), 4 aggregates, 5 prefixes.

#if USE_SUBGROUPS
#extension GL_KHR_shader_subgroup_basic : require
#extension GL_KHR_shader_subgroup_arithmetic : require
#endif

layout(local_size_x = LOCAL_SIZE) in;

uniform uint n;
uniform uint group_count;

#if DATA_UINT
#define T uint
#define ZERO 0u
#else
#define T float
#define ZERO 0.0
#endif
#define BLOCK BLOCK_ELEMENTS
#define PAD(i) ((i) + ((i) >> 5))  // one shared word in 32 skipped: no bank-aligned stride
#define TILE_WORDS (BLOCK + BLOCK / 32)

layout(std430, binding = 0) readonly buffer In { T x[]; };
layout(std430, binding = 1) buffer Out { T out_data[]; };
layout(std430, binding = 2) buffer Side { T side[]; };

uint flat_group() { return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x; }

#if defined(KERNEL_SCAN_BLOCKS) || defined(KERNEL_LOOKBACK)
shared T tile[TILE_WORDS];
shared T s[LOCAL_SIZE];
shared T total;

// The exclusive prefix of `value` among the group's invocations; the group's total to `total`.
#if USE_SUBGROUPS == 0
T group_exclusive(T value, uint lid) {
    s[lid] = value;
    barrier();
    for (uint d = 1u; d < uint(LOCAL_SIZE); d <<= 1) {  // Blelloch up-sweep
        uint i = (lid + 1u) * 2u * d - 1u;
        if (i < uint(LOCAL_SIZE)) s[i] += s[i - d];
        barrier();
    }
    if (lid == 0u) {
        total = s[LOCAL_SIZE - 1];
        s[LOCAL_SIZE - 1] = ZERO;
    }
    barrier();
    for (uint d = uint(LOCAL_SIZE) >> 1; d >= 1u; d >>= 1) {  // down-sweep
        uint i = (lid + 1u) * 2u * d - 1u;
        if (i < uint(LOCAL_SIZE)) {
            T left = s[i - d];
            s[i - d] = s[i];
            s[i] += left;
        }
        barrier();
    }
    T mine = s[lid];
    barrier();
    return mine;
}
#else
T group_exclusive(T value, uint lid) {
    T inclusive = subgroupInclusiveAdd(value);
    if (gl_SubgroupInvocationID == gl_SubgroupSize - 1u || lid == uint(LOCAL_SIZE - 1)) s[gl_SubgroupID] = inclusive;
    barrier();
    if (gl_SubgroupID == 0u) {  // the first subgroup scans the subgroups' totals
        uint lane = gl_SubgroupInvocationID;
        T t = lane < gl_NumSubgroups ? s[lane] : ZERO;
        T scanned = subgroupInclusiveAdd(t);
        if (lane < gl_NumSubgroups) s[lane] = scanned - t;
        if (lane == gl_NumSubgroups - 1u) total = scanned;
    }
    barrier();
    T mine = s[gl_SubgroupID] + inclusive - value;
    barrier();
    return mine;
}
#endif

// Stage the block, scan each invocation's ITEMS consecutive values in place, then across the
// group: returns this invocation's prefix within the block.
T tile_scan(uint base, uint lid) {
    for (uint k = 0u; k < uint(ITEMS); ++k) {
        uint i = k * uint(LOCAL_SIZE) + lid;
        tile[PAD(i)] = base + i < n ? x[base + i] : ZERO;
    }
    barrier();
    T run = ZERO;
    for (uint k = 0u; k < uint(ITEMS); ++k) {
        uint i = lid * uint(ITEMS) + k;
        T v = tile[PAD(i)];
        tile[PAD(i)] = run;
        run += v;
    }
    return group_exclusive(run, lid);
}

void tile_store(uint base, uint lid, T prefix) {
    for (uint k = 0u; k < uint(ITEMS); ++k) {
        uint i = lid * uint(ITEMS) + k;
        tile[PAD(i)] += prefix;
    }
    barrier();
    for (uint k = 0u; k < uint(ITEMS); ++k) {
        uint i = k * uint(LOCAL_SIZE) + lid;
        if (base + i < n) out_data[base + i] = tile[PAD(i)];
    }
}
#endif

#if defined(KERNEL_SCAN_BLOCKS)
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint lid = gl_LocalInvocationID.x, base = group * uint(BLOCK);
    T prefix = tile_scan(base, lid);
    tile_store(base, lid, prefix);
    if (lid == 0u) side[group] = total;
}

#elif defined(KERNEL_ADD_OFFSETS)
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint i = group * uint(LOCAL_SIZE) + gl_LocalInvocationID.x;
    if (i < n) out_data[i] += side[i / uint(BLOCK)];
}

#elif defined(KERNEL_CHUNK_SUMS)
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint item = group * uint(LOCAL_SIZE) + gl_LocalInvocationID.x, base = item * uint(ITEMS);
    if (base >= n) return;
    T acc = ZERO;
    for (uint k = 0u; k < uint(ITEMS); ++k) {
        if (base + k < n) acc += x[base + k];
    }
    side[item] = acc;
}

#elif defined(KERNEL_SCAN_CHUNKS)
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint item = group * uint(LOCAL_SIZE) + gl_LocalInvocationID.x, base = item * uint(ITEMS);
    if (base >= n) return;
    T run = side[item];
    for (uint k = 0u; k < uint(ITEMS); ++k) {
        if (base + k < n) {
            T v = x[base + k];
            out_data[base + k] = run;
            run += v;
        }
    }
}

#elif defined(KERNEL_LOOKBACK)
// Decoupled look-back, as in scan.cl: block index from an atomic counter, aggregate published
// (flag 1) before the walk back, inclusive prefix (flag 2) after. Values travel as uint bits
// through atomics too (GLSL has no volatile, and a compiler may otherwise hoist a plain load
// above the flag's atomic read), each written before its flag with a buffer barrier between.
layout(std430, binding = 3) coherent buffer State { uint state[]; };
layout(std430, binding = 4) coherent buffer Aggregates { uint aggregates[]; };
layout(std430, binding = 5) coherent buffer Prefixes { uint prefixes[]; };
#if DATA_UINT
#define TO_BITS(v) (v)
#define FROM_BITS(b) (b)
#else
#define TO_BITS(v) floatBitsToUint(v)
#define FROM_BITS(b) uintBitsToFloat(b)
#endif
shared uint block_id;
shared T exclusive;
#define FLAG_AGGREGATE 1u
#define FLAG_PREFIX 2u

// A walk that has not found a prefix after 2^31 polls poisons the block's result instead of
// passing for one (2^31, not 2^32 - 1: NVIDIA's GLSL compiler reads a 0xFFFFFFFF bound as a
// negative trip count and refuses the shader). (llvmpipe ends every loop after 65535 iterations, nested ones included, which
// is why the host does not run this entry there.)
#if DATA_UINT
#define POISON 0xFFFFFFFFu
#else
#define POISON uintBitsToFloat(0x7FC00000u)
#endif

T look_back(uint block, T aggregate) {
    if (block == 0u) {
        atomicExchange(prefixes[0], TO_BITS(aggregate));
        memoryBarrierBuffer();
        atomicExchange(state[1], FLAG_PREFIX);
        return ZERO;
    }
    atomicExchange(aggregates[block], TO_BITS(aggregate));
    memoryBarrierBuffer();
    atomicExchange(state[1u + block], FLAG_AGGREGATE);
    T before = ZERO;
    uint j = block - 1u;
    bool found = false;
    for (uint polls = 0u; polls < 0x7FFFFFFFu && !found; ++polls) {
        uint flag = atomicOr(state[1u + j], 0u);
        if (flag == 0u) continue;  // that block has started but not published: wait for it
        memoryBarrierBuffer();
        if (flag == FLAG_PREFIX) {
            before += FROM_BITS(atomicOr(prefixes[j], 0u));
            found = true;
        } else {
            before += FROM_BITS(atomicOr(aggregates[j], 0u));
            --j;
        }
    }
    if (!found) before = POISON;
    atomicExchange(prefixes[block], TO_BITS(before + aggregate));
    memoryBarrierBuffer();
    atomicExchange(state[1u + block], FLAG_PREFIX);
    return before;
}

void main() {
    if (flat_group() >= group_count) return;
    uint lid = gl_LocalInvocationID.x;
    if (lid == 0u) block_id = atomicAdd(state[0], 1u);
    barrier();
    uint block = block_id, base = block * uint(BLOCK);
    T prefix = tile_scan(base, lid);  // the block's own scan first: its successors wait on it
    if (lid == 0u) exclusive = look_back(block, total);
    barrier();
    tile_store(base, lid, prefix + exclusive);
}
#endif

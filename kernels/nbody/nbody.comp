#version 430
// All-pairs softened gravity, one semi-implicit Euler step (GPU Gems 3 ch. 31): the GLSL twin of
// nbody.cl, on the launch geometry of gpgpu/workloads/nbody/geometry.py.
//
// Injected after #version: KERNEL_NAIVE (1: global loads, 0: shared-memory tiles), LOCAL_SIZE (the
// work-group and the tile), BODIES (bodies per invocation, one vector: 1, 2 or 4), UNROLL (0: the
// plain tile loop; else interactions per trip, a power of two dividing LOCAL_SIZE), RSQRT_NEWTON,
// SOFTENING2 and DT (float32 literals).
// Uniforms: n (bodies), group_count (work-groups; the host folds them into a 2-D dispatch),
// j_begin / j_end (the source bodies this dispatch gathers: llvmpipe ends every loop after 65535
// trips, so there the host splits the gather into chunks) and chunk_flags (1: start from the
// partial sums in acc; 2: last chunk, integrate; neither: store the partial sums to acc).
// Bindings: 0 pos (vec4, mass in w), 1 vel (vec4, w copied), 2 pos_out, 3 vel_out, 4 acc.
// Invocation l of group g owns bodies g * LOCAL_SIZE * BODIES + l + k * LOCAL_SIZE, k < BODIES.

layout(local_size_x = LOCAL_SIZE) in;

uniform uint n;
uniform uint group_count;
uniform uint j_begin;
uniform uint j_end;
uniform uint chunk_flags;

layout(std430, binding = 0) readonly buffer Pos { vec4 pos[]; };
layout(std430, binding = 1) readonly buffer Vel { vec4 vel[]; };
layout(std430, binding = 2) writeonly buffer PosOut { vec4 pos_out[]; };
layout(std430, binding = 3) writeonly buffer VelOut { vec4 vel_out[]; };
layout(std430, binding = 4) buffer Acc { vec4 acc[]; };

#if BODIES == 1
#define VEC float
#define IVEC int
#define LANE(v, k) (v)
#elif BODIES == 2
#define VEC vec2
#define IVEC ivec2
#define LANE(v, k) (v)[k]
#else
#define VEC vec4
#define IVEC ivec4
#define LANE(v, k) (v)[k]
#endif

VEC inv_sqrt(VEC d2) {
#if RSQRT_NEWTON
    // A bit-trick seed (0x5f375a86, Lomont), two Newton steps and a final correction: 1.2 ulp on
    // multiply-adds only, for drivers whose inversesqrt is a square root and a divide.
    VEC h = 0.5 * d2;
    VEC y = intBitsToFloat(0x5f375a86 - (floatBitsToInt(d2) >> 1));
    y = y * (1.5 - h * y * y);
    y = y * (1.5 - h * y * y);
    return y + y * (0.5 - h * y * y);
#else
    return inversesqrt(d2);
#endif
}

// One interaction of the invocation's bodies (xi, yi, zi: one lane each) with body q.
#define INTERACT(q)                                                        \
    {                                                                      \
        vec4 body = (q);                                                   \
        VEC rx = body.x - xi, ry = body.y - yi, rz = body.z - zi;          \
        VEC d2 = SOFTENING2 + rx * rx + ry * ry + rz * rz;                 \
        VEC inv = inv_sqrt(d2);                                            \
        VEC w = body.w * (inv * inv * inv);                                \
        ax += w * rx;                                                      \
        ay += w * ry;                                                      \
        az += w * rz;                                                      \
    }

uint flat_group() { return gl_WorkGroupID.y * gl_NumWorkGroups.x + gl_WorkGroupID.x; }

// The last chunk integrates (v' = v + a dt, x' = x + v' dt, w copied); the others keep the sums.
void finish(uint i, float ax, float ay, float az) {
    if ((chunk_flags & 2u) == 0u) {
        acc[i] = vec4(ax, ay, az, 0.0);
        return;
    }
    vec4 p = pos[i];
    vec4 v = vel[i];
    v.x += ax * DT;
    v.y += ay * DT;
    v.z += az * DT;
    vel_out[i] = v;
    pos_out[i] = vec4(p.x + v.x * DT, p.y + v.y * DT, p.z + v.z * DT, p.w);
}

#if KERNEL_NAIVE
void main() {
    uint group = flat_group();
    if (group >= group_count) return;
    uint i = group * uint(LOCAL_SIZE) + gl_LocalInvocationID.x;
    if (i >= n) return;
    vec4 p = pos[i];
    float xi = p.x, yi = p.y, zi = p.z;
    float ax = 0.0, ay = 0.0, az = 0.0;
    if ((chunk_flags & 1u) != 0u) {
        vec4 partial = acc[i];
        ax = partial.x;
        ay = partial.y;
        az = partial.z;
    }
    for (uint j = j_begin; j < j_end; ++j) INTERACT(pos[j])
    finish(i, ax, ay, az);
}

#else
shared vec4 tile[LOCAL_SIZE];

#define STEP1(j) INTERACT(tile[j])
#define STEP2(j) STEP1(j) STEP1((j) + 1)
#define STEP4(j) STEP2(j) STEP2((j) + 2)
#define STEP8(j) STEP4(j) STEP4((j) + 4)
#define STEP16(j) STEP8(j) STEP8((j) + 8)
#define STEP32(j) STEP16(j) STEP16((j) + 16)
#if UNROLL == 2
#define UNROLLED(j) STEP2(j)
#elif UNROLL == 4
#define UNROLLED(j) STEP4(j)
#elif UNROLL == 8
#define UNROLLED(j) STEP8(j)
#elif UNROLL == 16
#define UNROLLED(j) STEP16(j)
#elif UNROLL == 32
#define UNROLLED(j) STEP32(j)
#else
#define UNROLLED(j) STEP1(j)
#endif

void main() {
    uint group = flat_group();
    if (group >= group_count) return;  // the whole group: no barrier is left waiting
    uint lid = gl_LocalInvocationID.x;
    uint base = group * uint(LOCAL_SIZE * BODIES) + lid;
    VEC xi, yi, zi, ax, ay, az;
    for (int k = 0; k < BODIES; ++k) {
        uint i = min(base + uint(k * LOCAL_SIZE), n - 1u);  // past n: a copy, never stored
        vec4 p = pos[i];
        LANE(xi, k) = p.x;
        LANE(yi, k) = p.y;
        LANE(zi, k) = p.z;
        vec4 partial = (chunk_flags & 1u) != 0u ? acc[i] : vec4(0.0);
        LANE(ax, k) = partial.x;
        LANE(ay, k) = partial.y;
        LANE(az, k) = partial.z;
    }
    // Past the end the tile holds massless bodies at the origin: their terms are exactly zero
    // (d2 >= SOFTENING2 > 0), so the tail needs no test inside the loop.
    for (uint start = j_begin; start < j_end; start += uint(LOCAL_SIZE)) {
        uint j = start + lid;
        tile[lid] = j < j_end ? pos[j] : vec4(0.0);
        memoryBarrierShared();
        barrier();
#if UNROLL == 0
        for (int jj = 0; jj < LOCAL_SIZE; ++jj) { STEP1(jj) }
#else
        for (int jj = 0; jj < LOCAL_SIZE; jj += UNROLL) { UNROLLED(jj) }
#endif
        barrier();
    }
    for (int k = 0; k < BODIES; ++k) {
        uint i = base + uint(k * LOCAL_SIZE);
        if (i < n) finish(i, LANE(ax, k), LANE(ay, k), LANE(az, k));
    }
}
#endif

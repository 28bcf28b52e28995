// All-pairs softened gravity, one semi-implicit Euler step (GPU Gems 3 ch. 31): the OpenCL twin of
// nbody.comp and nbody_warp.py, on the launch geometry of gpgpu/workloads/nbody/geometry.py.
//
// Defines: KERNEL_NAIVE (1: nbody_naive, 0: nbody_tiled), LOCAL_SIZE (the work-group, and the tile of the tiled kernel), BODIES (bodies per
// work-item, held as one vector: 1, 2, 4, 8 or 16), UNROLL (0: the plain tile loop; else
// interactions per trip of it, a power of two dividing LOCAL_SIZE), RSQRT_NEWTON (0: rsqrt();
// 1: bit-trick seed and two Newton steps, FMA pipes only), SOFTENING2 and DT (float32 literals).
// Buffers: pos (float4, mass in w), vel (float4, w copied), pos_out, vel_out; n bodies.
// Work-item l of group g owns bodies g * LOCAL_SIZE * BODIES + l + k * LOCAL_SIZE, k < BODIES.

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)

#if BODIES == 1
typedef float vec_t;
typedef int ivec_t;
#define AS_VEC(x) as_float(x)
#define AS_IVEC(x) as_int(x)
#else
typedef CAT(float, BODIES) vec_t;
typedef CAT(int, BODIES) ivec_t;
#define AS_VEC(x) CAT(as_float, BODIES)(x)
#define AS_IVEC(x) CAT(as_int, BODIES)(x)
#endif

inline vec_t inv_sqrt(vec_t d2) {
#if RSQRT_NEWTON
    // x86 has no full-precision rsqrt: rsqrt() is a square root and a divide, the slowest two
    // instructions in the loop. The seed (0x5f375a86, Lomont) is within 0.18%; two Newton steps
    // and a final correction y + y (1/2 - x/2 y^2) bring it to 1.2 ulp, all multiply-adds.
    const vec_t h = 0.5f * d2;
    vec_t y = AS_VEC((ivec_t)0x5f375a86 - (AS_IVEC(d2) >> 1));
    y = y * (1.5f - h * y * y);
    y = y * (1.5f - h * y * y);
    return y + y * (0.5f - h * y * y);
#else
    return rsqrt(d2);
#endif
}

// One interaction of the work-item's bodies (xi, yi, zi: one lane each) with body q.
#define INTERACT(q)                                                        \
    {                                                                      \
        const float4 body = (q);                                           \
        const vec_t rx = body.x - xi, ry = body.y - yi, rz = body.z - zi;  \
        const vec_t d2 = SOFTENING2 + rx * rx + ry * ry + rz * rz;         \
        const vec_t inv = inv_sqrt(d2);                                    \
        const vec_t w = body.w * (inv * inv * inv);                        \
        ax += w * rx;                                                      \
        ay += w * ry;                                                      \
        az += w * rz;                                                      \
    }

// The tile loop's body UNROLL times, in order (the same additions as the plain loop).
#define STEP1(j) INTERACT(tile[j])
#define STEP2(j) STEP1(j) STEP1((j) + 1)
#define STEP4(j) STEP2(j) STEP2((j) + 2)
#define STEP8(j) STEP4(j) STEP4((j) + 4)
#define STEP16(j) STEP8(j) STEP8((j) + 8)
#define STEP32(j) STEP16(j) STEP16((j) + 16)

// v' = v + a dt, x' = x + v' dt, masses and w copied.
inline void integrate(__global const float4* pos, __global const float4* vel, __global float4* pos_out,
                      __global float4* vel_out, uint i, float ax, float ay, float az) {
    const float4 p = pos[i];
    float4 v = vel[i];
    v.x += ax * DT;
    v.y += ay * DT;
    v.z += az * DT;
    vel_out[i] = v;
    pos_out[i] = (float4)(p.x + v.x * DT, p.y + v.y * DT, p.z + v.z * DT, p.w);
}

#if KERNEL_NAIVE
// naive: every source body straight from global memory (the caches do what they can). BODIES is 1.
__kernel void nbody_naive(__global const float4* pos, __global const float4* vel, __global float4* pos_out,
                          __global float4* vel_out, const uint n) {
    const uint i = get_global_id(0);
    if (i >= n) return;
    const float4 p = pos[i];
    const vec_t xi = p.x, yi = p.y, zi = p.z;
    vec_t ax = 0.0f, ay = 0.0f, az = 0.0f;
    for (uint j = 0; j < n; ++j) { INTERACT(pos[j]) }
    integrate(pos, vel, pos_out, vel_out, i, ax, ay, az);
}

#else

// tiled (GPU Gems): the group stages LOCAL_SIZE bodies, barrier, each work-item gathers the tile
// for its BODIES bodies. Past n the tile holds massless bodies at the origin: their terms are
// exactly zero (d2 >= SOFTENING2 > 0), so the tail needs no test inside the loop.
__kernel __attribute__((reqd_work_group_size(LOCAL_SIZE, 1, 1)))
void nbody_tiled(__global const float4* pos, __global const float4* vel, __global float4* pos_out,
                 __global float4* vel_out, const uint n) {
    __local float4 tile[LOCAL_SIZE];
    const uint lid = get_local_id(0);
    const uint base = get_group_id(0) * (LOCAL_SIZE * BODIES) + lid;
    float lane_x[BODIES], lane_y[BODIES], lane_z[BODIES];
    for (int k = 0; k < BODIES; ++k) {
        const float4 p = pos[min(base + k * LOCAL_SIZE, n - 1)];  // past n: a copy, never stored
        lane_x[k] = p.x;
        lane_y[k] = p.y;
        lane_z[k] = p.z;
    }
#if BODIES == 1
    const vec_t xi = lane_x[0], yi = lane_y[0], zi = lane_z[0];
#else
    const vec_t xi = CAT(vload, BODIES)(0, lane_x), yi = CAT(vload, BODIES)(0, lane_y),
                zi = CAT(vload, BODIES)(0, lane_z);
#endif
    vec_t ax = 0.0f, ay = 0.0f, az = 0.0f;
    for (uint start = 0; start < n; start += LOCAL_SIZE) {
        const uint j = start + lid;
        tile[lid] = j < n ? pos[j] : (float4)(0.0f);
        barrier(CLK_LOCAL_MEM_FENCE);
#if UNROLL == 0
        for (int jj = 0; jj < LOCAL_SIZE; ++jj) { STEP1(jj) }
#else
        for (int jj = 0; jj < LOCAL_SIZE; jj += UNROLL) { CAT(STEP, UNROLL)(jj) }  // several statements: braces
#endif
        barrier(CLK_LOCAL_MEM_FENCE);
    }
#if BODIES == 1
    lane_x[0] = ax;
    lane_y[0] = ay;
    lane_z[0] = az;
#else
    CAT(vstore, BODIES)(ax, 0, lane_x);
    CAT(vstore, BODIES)(ay, 0, lane_y);
    CAT(vstore, BODIES)(az, 0, lane_z);
#endif
    for (int k = 0; k < BODIES; ++k) {
        const uint i = base + k * LOCAL_SIZE;
        if (i < n) integrate(pos, vel, pos_out, vel_out, i, lane_x[k], lane_y[k], lane_z[k]);
    }
}
#endif

// The particle pipeline's simulation step (gpgpu/workloads/interop/pipeline.py): free fall in
// the box [-1, 1]^3 with bouncing walls, one work-item a particle, in place. float4 positions
// (w = 1) are what the GL vertex buffer takes as they lie. The same arithmetic as points_warp.py.

__kernel void fall(__global float4 *pos, __global float4 *vel, uint n, float dt, float gravity,
                   float restitution) {
    uint i = get_global_id(0);
    if (i >= n) return;
    float4 p = pos[i], v = vel[i];
    v.y -= gravity * dt;
    p.xyz += v.xyz * dt;
    // a wall reflects the particle back inside and its normal velocity, scaled
    if (p.x < -1.0f) { p.x = -2.0f - p.x; v.x = -v.x * restitution; }
    if (p.x > 1.0f) { p.x = 2.0f - p.x; v.x = -v.x * restitution; }
    if (p.y < -1.0f) { p.y = -2.0f - p.y; v.y = -v.y * restitution; }
    if (p.y > 1.0f) { p.y = 2.0f - p.y; v.y = -v.y * restitution; }
    if (p.z < -1.0f) { p.z = -2.0f - p.z; v.z = -v.z * restitution; }
    if (p.z > 1.0f) { p.z = 2.0f - p.z; v.z = -v.z * restitution; }
    pos[i] = p;
    vel[i] = v;
}

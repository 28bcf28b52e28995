#version 430
// General 2-D convolution (correlation) with a K x K mask, clamp-to-edge: the GLSL twin of
// conv2d.cl. Injected after #version: RADIUS (K = 2 RADIUS + 1), GROUP_X, GROUP_Y, MASK_MODE
// (0 a std140 uniform block, 1 a std430 storage buffer, 2 compile-time MASK_LIST), MASK_LIST
// (mode 2 only), and exactly one entry: KERNEL_DIRECT, KERNEL_LOCAL or KERNEL_IMAGE.
// Uniforms: width, height. Bindings: storage 0 src, 1 dst, 2 mask (mode 1); uniform block 0
// mask (mode 0); texture unit 0 the sampled source (KERNEL_IMAGE). Taps are added in the same
// order as conv2d.cl (rows j, then columns i, one accumulator).

#define K (2 * RADIUS + 1)
#define TAPS (K * K)

layout(local_size_x = GROUP_X, local_size_y = GROUP_Y) in;

uniform int width;
uniform int height;

#if MASK_MODE == 0
// std140 pads every float array element to 16 bytes: pack four mask values per vec4 instead.
layout(std140, binding = 0) uniform Mask { vec4 mask_v[(TAPS + 3) / 4]; };
#define MASK(j, i) mask_v[((j) * K + (i)) / 4][((j) * K + (i)) % 4]
#elif MASK_MODE == 1
layout(std430, binding = 2) readonly buffer Mask { float mask[]; };
#define MASK(j, i) mask[(j) * K + (i)]
#else
const float compiled_mask[TAPS] = float[](MASK_LIST);
#define MASK(j, i) compiled_mask[(j) * K + (i)]
#endif

#if defined(KERNEL_IMAGE)
layout(binding = 0) uniform sampler2D src_tex;
#else
layout(std430, binding = 0) readonly buffer Src { float src[]; };
#endif
layout(std430, binding = 1) writeonly buffer Dst { float dst[]; };

int clamp_index(int i, int n) { return clamp(i, 0, n - 1); }

#if defined(KERNEL_DIRECT)
// direct: K x K taps straight from the storage buffer.
void main() {
    const int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y);
    if (x >= width || y >= height) return;
    float total = 0.0;
    for (int j = 0; j < K; ++j) {
        const int row = clamp_index(y + j - RADIUS, height) * width;
        for (int i = 0; i < K; ++i) total += MASK(j, i) * src[row + clamp_index(x + i - RADIUS, width)];
    }
    dst[y * width + x] = total;
}

#elif defined(KERNEL_LOCAL)
// local-tile: stage the group's tile plus a RADIUS apron on all sides (clamped) in shared
// memory. Every invocation loads before the barrier, edge ones included, so none skips it.
#define TILE_W (GROUP_X + 2 * RADIUS)
#define TILE_H (GROUP_Y + 2 * RADIUS)
shared float tile[TILE_H][TILE_W];

void main() {
    const int lx = int(gl_LocalInvocationID.x), ly = int(gl_LocalInvocationID.y);
    const int x0 = int(gl_WorkGroupID.x) * GROUP_X - RADIUS, y0 = int(gl_WorkGroupID.y) * GROUP_Y - RADIUS;
    for (int j = ly; j < TILE_H; j += GROUP_Y) {
        const int row = clamp_index(y0 + j, height) * width;
        for (int i = lx; i < TILE_W; i += GROUP_X) tile[j][i] = src[row + clamp_index(x0 + i, width)];
    }
    memoryBarrierShared();
    barrier();
    const int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y);
    if (x >= width || y >= height) return;
    float total = 0.0;
    for (int j = 0; j < K; ++j)
        for (int i = 0; i < K; ++i) total += MASK(j, i) * tile[ly + j][lx + i];
    dst[y * width + x] = total;
}

#elif defined(KERNEL_IMAGE)
// image: taps through the texture unit. texelFetch ignores the wrap mode, so the taps go
// through textureLod at texel centres in normalised coordinates: the sampler's CLAMP_TO_EDGE
// does the clamping and NEAREST picks the texel ((x + 0.5) / width is exact for a power-of-two
// width, and a centre is half a texel from any rounding boundary).
void main() {
    const int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y);
    if (x >= width || y >= height) return;
    const vec2 texel = 1.0 / vec2(width, height);
    float total = 0.0;
    for (int j = 0; j < K; ++j) {
        const float v = (float(y + j - RADIUS) + 0.5) * texel.y;
        for (int i = 0; i < K; ++i)
            total += MASK(j, i) * textureLod(src_tex, vec2((float(x + i - RADIUS) + 0.5) * texel.x, v), 0.0).r;
    }
    dst[y * width + x] = total;
}
#endif

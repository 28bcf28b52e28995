#version 430
// Separable Gaussian blur, clamp-to-edge: the GLSL twin of blur.cl. Injected after #version:
// RADIUS, GROUP_X, GROUP_Y, WEIGHTS_MODE (0 a std140 uniform block, 1 a std430 storage buffer,
// 2 compile-time WEIGHT_LIST), WEIGHT_LIST (mode 2 only), and exactly one entry: KERNEL_DIRECT,
// KERNEL_ROWS, KERNEL_COLUMNS, KERNEL_ROWS_LOCAL, KERNEL_COLUMNS_LOCAL, KERNEL_FUSED_LOCAL, KERNEL_ROWS_IMAGE or
// KERNEL_COLUMNS_IMAGE. Uniforms: width, height. Images are row-major float32.
// Bindings: storage 0 src, 1 dst, 2 weights (mode 1); uniform block 0 weights (mode 0);
// texture unit 0 the sampled source (image entries); image unit 0 the row pass's output.
// Indices are clamped, never read out of range; the dispatch covers the image with
// GROUP_X x GROUP_Y work-groups whose edge invocations idle.

#define TAPS (2 * RADIUS + 1)
#ifndef WEIGHT_COUNT
#define WEIGHT_COUNT TAPS  // linear-sampling passes 2 x MERGED floats: (offset, weight) pairs
#endif

layout(local_size_x = GROUP_X, local_size_y = GROUP_Y) in;

uniform int width;
uniform int height;

#if WEIGHTS_MODE == 0
// std140 pads every float array element to 16 bytes: pack four weights per vec4 instead.
layout(std140, binding = 0) uniform Weights { vec4 weights_v[(WEIGHT_COUNT + 3) / 4]; };
#define WEIGHT(k) weights_v[(k) / 4][(k) % 4]
#elif WEIGHTS_MODE == 1
layout(std430, binding = 2) readonly buffer Weights { float weights[]; };
#define WEIGHT(k) weights[(k)]
#else
const float compiled_weights[WEIGHT_COUNT] = float[](WEIGHT_LIST);
#define WEIGHT(k) compiled_weights[(k)]
#endif

#if defined(KERNEL_ROWS_IMAGE) || defined(KERNEL_COLUMNS_IMAGE) || defined(KERNEL_ROWS_LINEAR) || \
    defined(KERNEL_COLUMNS_LINEAR)
layout(binding = 0) uniform sampler2D src_tex;
#else
layout(std430, binding = 0) readonly buffer Src { float src[]; };
#endif
#if !defined(KERNEL_ROWS_IMAGE) && !defined(KERNEL_ROWS_LINEAR)
layout(std430, binding = 1) writeonly buffer Dst { float dst[]; };
#endif

int clamp_index(int i, int n) { return clamp(i, 0, n - 1); }

#if defined(KERNEL_DIRECT)
// direct-2d: every output reads (2r+1)^2 taps of the input, weights as an outer product.
void main() {
    const int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y);
    if (x >= width || y >= height) return;
    float total = 0.0;
    for (int j = 0; j < TAPS; ++j) {
        const int yy = clamp_index(y + j - RADIUS, height);
        float row = 0.0;
        for (int i = 0; i < TAPS; ++i)
            row += WEIGHT(i) * src[yy * width + clamp_index(x + i - RADIUS, width)];
        total += WEIGHT(j) * row;
    }
    dst[y * width + x] = total;
}

#elif defined(KERNEL_ROWS)
// separable-global: row pass, then (another dispatch) the column pass, straight from buffers.
void main() {
    const int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y);
    if (x >= width || y >= height) return;
    float total = 0.0;
    if (x >= RADIUS && x + RADIUS < width) {  // interior: unclamped, as blur.cl (CPUs vectorise it)
        for (int i = 0; i < TAPS; ++i) total += WEIGHT(i) * src[y * width + x + i - RADIUS];
    } else {
        for (int i = 0; i < TAPS; ++i) total += WEIGHT(i) * src[y * width + clamp_index(x + i - RADIUS, width)];
    }
    dst[y * width + x] = total;
}

#elif defined(KERNEL_COLUMNS)
void main() {
    const int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y);
    if (x >= width || y >= height) return;
    float total = 0.0;
    if (y >= RADIUS && y + RADIUS < height) {  // interior: the same taps, same order, unclamped
        for (int j = 0; j < TAPS; ++j) total += WEIGHT(j) * src[(y + j - RADIUS) * width + x];
    } else {
        for (int j = 0; j < TAPS; ++j) total += WEIGHT(j) * src[clamp_index(y + j - RADIUS, height) * width + x];
    }
    dst[y * width + x] = total;
}

#elif defined(KERNEL_ROWS_LOCAL)
// separable-local: stage the group's rows plus a RADIUS apron each side (clamped) in shared
// memory. Every invocation loads before the barrier, edge ones included, so none skips it.
shared float tile[GROUP_Y][GROUP_X + 2 * RADIUS];

void main() {
    const int lx = int(gl_LocalInvocationID.x), ly = int(gl_LocalInvocationID.y);
    const int x0 = int(gl_WorkGroupID.x) * GROUP_X - RADIUS;
    const int y = min(int(gl_GlobalInvocationID.y), height - 1);
    for (int i = lx; i < GROUP_X + 2 * RADIUS; i += GROUP_X)
        tile[ly][i] = src[y * width + clamp_index(x0 + i, width)];
    memoryBarrierShared();
    barrier();
    const int x = int(gl_GlobalInvocationID.x);
    if (x >= width || int(gl_GlobalInvocationID.y) >= height) return;
    float total = 0.0;
    for (int i = 0; i < TAPS; ++i) total += WEIGHT(i) * tile[ly][lx + i];
    dst[y * width + x] = total;
}

#elif defined(KERNEL_COLUMNS_LOCAL)
shared float tile[GROUP_Y + 2 * RADIUS][GROUP_X];

void main() {
    const int lx = int(gl_LocalInvocationID.x), ly = int(gl_LocalInvocationID.y);
    const int y0 = int(gl_WorkGroupID.y) * GROUP_Y - RADIUS;
    const int x = min(int(gl_GlobalInvocationID.x), width - 1);
    for (int j = ly; j < GROUP_Y + 2 * RADIUS; j += GROUP_Y)
        tile[j][lx] = src[clamp_index(y0 + j, height) * width + x];
    memoryBarrierShared();
    barrier();
    const int y = int(gl_GlobalInvocationID.y);
    if (int(gl_GlobalInvocationID.x) >= width || y >= height) return;
    float total = 0.0;
    for (int j = 0; j < TAPS; ++j) total += WEIGHT(j) * tile[ly + j][lx];
    dst[y * width + x] = total;
}

#elif defined(KERNEL_FUSED_LOCAL)
// fused-local: one dispatch, both passes through shared memory (as blur.cl's blur_fused_local):
// stage the tile plus a four-sided apron, blur the rows of the whole band, then the columns.
#define FUSED_W (GROUP_X + 2 * RADIUS)
#define FUSED_H (GROUP_Y + 2 * RADIUS)
shared float tile[FUSED_H][FUSED_W];
shared float rows[FUSED_H][GROUP_X];
void main() {
    const int lx = int(gl_LocalInvocationID.x), ly = int(gl_LocalInvocationID.y);
    const int x0 = int(gl_WorkGroupID.x) * GROUP_X - RADIUS, y0 = int(gl_WorkGroupID.y) * GROUP_Y - RADIUS;
    for (int j = ly; j < FUSED_H; j += GROUP_Y)
        for (int i = lx; i < FUSED_W; i += GROUP_X)
            tile[j][i] = src[clamp_index(y0 + j, height) * width + clamp_index(x0 + i, width)];
    barrier();
    for (int j = ly; j < FUSED_H; j += GROUP_Y) {
        float total = 0.0;
        for (int i = 0; i < TAPS; ++i) total += WEIGHT(i) * tile[j][lx + i];
        rows[j][lx] = total;
    }
    barrier();
    const int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y);
    if (x >= width || y >= height) return;
    float total = 0.0;
    for (int j = 0; j < TAPS; ++j) total += WEIGHT(j) * rows[ly + j][lx];
    dst[y * width + x] = total;
}

#elif defined(KERNEL_ROWS_IMAGE)
// image: both passes read through the texture unit. texelFetch ignores the wrap mode, so the
// coordinates are clamped here (the texture is also set CLAMP_TO_EDGE / NEAREST).
layout(r32f, binding = 0) writeonly uniform image2D mid_img;

void main() {
    const int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y);
    if (x >= width || y >= height) return;
    float total = 0.0;
    for (int i = 0; i < TAPS; ++i)
        total += WEIGHT(i) * texelFetch(src_tex, ivec2(clamp_index(x + i - RADIUS, width), y), 0).r;
    imageStore(mid_img, ivec2(x, y), vec4(total, 0.0, 0.0, 1.0));
}

#elif defined(KERNEL_COLUMNS_IMAGE)
void main() {
    const int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y);
    if (x >= width || y >= height) return;
    float total = 0.0;
    for (int j = 0; j < TAPS; ++j)
        total += WEIGHT(j) * texelFetch(src_tex, ivec2(x, clamp_index(y + j - RADIUS, height)), 0).r;
    dst[y * width + x] = total;
}
#elif defined(KERNEL_ROWS_LINEAR)
// linear-sampling: MERGED bilinear fetches of (offset, weight) pairs, as blur.cl. The textures
// are LINEAR + CLAMP_TO_EDGE; texture() takes normalised coordinates at texel centres.
layout(r32f, binding = 0) writeonly uniform image2D mid_img;

void main() {
    const int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y);
    if (x >= width || y >= height) return;
    const vec2 size = vec2(width, height);
    float total = 0.0;
    for (int k = 0; k < MERGED; ++k)
        total += WEIGHT(2 * k + 1) * texture(src_tex, vec2(x + 0.5 + WEIGHT(2 * k), y + 0.5) / size).r;
    imageStore(mid_img, ivec2(x, y), vec4(total, 0.0, 0.0, 1.0));
}

#elif defined(KERNEL_COLUMNS_LINEAR)
void main() {
    const int x = int(gl_GlobalInvocationID.x), y = int(gl_GlobalInvocationID.y);
    if (x >= width || y >= height) return;
    const vec2 size = vec2(width, height);
    float total = 0.0;
    for (int k = 0; k < MERGED; ++k)
        total += WEIGHT(2 * k + 1) * texture(src_tex, vec2(x + 0.5, y + 0.5 + WEIGHT(2 * k)) / size).r;
    dst[y * width + x] = total;
}
#endif

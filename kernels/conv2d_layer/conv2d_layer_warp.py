"""CNN convolution layer in NVIDIA Warp: the twin of conv2d_layer.cl (read it for the GEMM view and
the tap orders: (c, r, s) for nchw, (r, s, c) for nhwc, the weights a (K, C R R) matrix in the same
order). The image and the output are flat float arrays indexed as their layout says.

Kernel factories (`functools.cache`d, one Warp module each via module="unique") capture what is
swept as compile-time constants (activation, layout, filter side, work per thread); the sizes are
arguments.

- direct: thread (z, y, x) computes pixel (y, x) of image z / blocks for `per_item` filters.
- im2col: thread (m, j) writes cols[m, j], the input under tap j of pixel m (zero in the padding);
  gemm's SIMT register-blocked kernel (kernels/gemm/gemm_warp.py) multiplies it; nchw_store
  scatters its (M, K) result into channel planes for the nchw layout.
- implicit: gemm's SIMT register block (R pixels x C filters per thread) whose X loads gather
  from the image directly: the im2col done on the fly, no buffer (SIMT code has no shared memory
  to stage a gathered slab in, so only the register half of the tiling).
"""

# no `from __future__ import annotations`: Warp reads the closures' types from live annotations

import functools

import warp as wp


@wp.func
def act_none(v: float):
    return v


@wp.func
def act_relu(v: float):
    return wp.max(v, 0.0)


ACTIVATIONS = {"none": act_none, "relu": act_relu}


@wp.func
def in_index(nhwc: int, i: int, c: int, y: int, x: int, C: int, H: int, W: int):
    if nhwc:
        return ((i * H + y) * W + x) * C + c
    return ((i * C + c) * H + y) * W + x


@wp.func
def gather(image: wp.array(dtype=float), nhwc: int, m: int, j: int, C: int, H: int, W: int, R: int):
    """The input under tap j of pixel m, zero in the padding."""
    plane = H * W
    i = m // plane
    p = m - i * plane
    if nhwc:
        c = j % C
        rs = j // C
    else:
        c = j // (R * R)
        rs = j - c * R * R
    y = p // W + rs // R - R // 2
    x = p % W + rs % R - R // 2
    v = float(0.0)
    if y >= 0 and y < H and x >= 0 and x < W:
        v = image[in_index(nhwc, i, c, y, x, C, H, W)]
    return v


@functools.cache
def direct_kernel(activation: str, nhwc: bool, side: int, per_item: int):
    act = ACTIVATIONS[activation]
    layout = int(nhwc)
    Acc = wp.types.vector(length=per_item, dtype=wp.float32)

    @wp.kernel(module="unique", enable_backward=False)
    def conv_direct(image: wp.array(dtype=float), w: wp.array2d(dtype=float), b: wp.array(dtype=float),
                    out: wp.array(dtype=float), C: int, K: int, H: int, W: int, blocks: int):
        z, y, x = wp.tid()
        i = z // blocks
        f0 = (z % blocks) * per_item
        acc = Acc()
        for r in range(side):
            sy = y + r - side // 2
            for s in range(side):
                sx = x + s - side // 2
                if sy >= 0 and sy < H and sx >= 0 and sx < W:
                    for c in range(C):
                        v = image[in_index(layout, i, c, sy, sx, C, H, W)]
                        if wp.static(nhwc):
                            j = (r * side + s) * C + c
                        else:
                            j = (c * side + r) * side + s
                        for f in range(per_item):
                            acc[f] = acc[f] + v * w[wp.min(f0 + f, K - 1), j]
        for f in range(per_item):
            k = f0 + f
            if k < K:
                if wp.static(nhwc):
                    at = ((i * H + y) * W + x) * K + k
                else:
                    at = ((i * K + k) * H + y) * W + x
                out[at] = act(acc[f] + b[k])

    return conv_direct


@functools.cache
def im2col_kernel(nhwc: bool, side: int):
    layout = int(nhwc)

    @wp.kernel(module="unique", enable_backward=False)
    def conv_im2col(image: wp.array(dtype=float), cols: wp.array2d(dtype=float), C: int, H: int, W: int):
        m, j = wp.tid()
        cols[m, j] = gather(image, layout, m, j, C, H, W, side)

    return conv_im2col


@functools.cache
def nchw_store_kernel():
    @wp.kernel(module="unique", enable_backward=False)
    def conv_nchw_store(rows: wp.array2d(dtype=float), out: wp.array(dtype=float), K: int, plane: int):
        m, k = wp.tid()
        i = m // plane
        out[(i * K + k) * plane + m % plane] = rows[m, k]

    return conv_nchw_store


@functools.cache
def implicit_kernel(activation: str, nhwc: bool, side: int, rows: int, cols: int):
    """Thread (a, c) owns pixels a R .. a R + R - 1 and filters c C .. c C + C - 1; pixels and
    filters past the ends read pixel M - 1 / filter K - 1 (never stored)."""
    act = ACTIVATIONS[activation]
    layout = int(nhwc)
    Block = wp.types.matrix(shape=(rows, cols), dtype=wp.float32)

    @wp.kernel(module="unique", enable_backward=False, module_options={"max_unroll": max(16, rows, cols)})
    def conv_implicit(image: wp.array(dtype=float), w: wp.array2d(dtype=float), b: wp.array(dtype=float),
                      out: wp.array(dtype=float), M: int, K: int, C: int, H: int, W: int):
        a, q = wp.tid()
        m0 = a * rows
        n0 = q * cols
        acc = Block()
        for j in range(C * side * side):
            for r in range(rows):
                v = gather(image, layout, wp.min(m0 + r, M - 1), j, C, H, W, side)
                for c in range(cols):
                    acc[r, c] = acc[r, c] + v * w[wp.min(n0 + c, K - 1), j]
        plane = H * W
        for r in range(rows):
            for c in range(cols):
                m = m0 + r
                k = n0 + c
                if m < M and k < K:
                    if wp.static(nhwc):
                        at = m * K + k
                    else:
                        at = ((m // plane) * K + k) * plane + m % plane
                    out[at] = act(acc[r, c] + b[k])

    return conv_implicit

"""Hand-offs between the APIs, each beside its staged copy through host memory (interop/README.md).

One concern a module, each usable outside the harness (they take the APIs' own objects):

    pointers   where an array of any API keeps its data (the zero-copy proof)
    dlpack     Warp <-> JAX, NumPy, CuPy by DLPack: views, no copy
    staged     the same moves through host memory: the twin every hand-off is measured against
    gl_cuda    GL buffer <-> Warp CUDA array through wp.RegisteredGLBuffer (map / unmap a frame)
    gl_cl      GL buffer <-> OpenCL buffer through cl_khr_gl_sharing, where a platform offers it
    images     pixels <-> GL texture, OpenCL image, Warp array (and back)
    frames     points from a GL vertex buffer rendered offscreen and read back

Every module imports its API inside the functions that need it: importing one costs nothing.
"""

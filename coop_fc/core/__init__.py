"""Pure control core: no sockets, clocks, files, threads or global state.

Conventions (docs/ARCHITECTURE.md): SI units; world frame ENU (z up), body frame FLU; vectors are
`Vec3` tuples of floats; quaternions are Hamilton `Quat` tuples (w, x, y, z) rotating body vectors
into the world frame. NED/FRD appear only in `frames`.
"""

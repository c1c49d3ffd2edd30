"""The launch fast path: :func:`launch` and :class:`_FastLaunch`.

Every kernel launch in ``tikernels`` goes through :func:`launch` (re-exported
by :mod:`tikernels._runtime`), under :data:`tikernels._runtime.LOCK`.  A
kernel's first call goes through Taichi; later calls with arguments of the
same kinds replay Taichi's C++ launch with the argument handling done once
(~25 us a launch instead of ~130 us: docs/studies/runtime-fast-launch.md).
"""

from __future__ import annotations

import ctypes

import numpy as np

from . import _runtime
from ._process import refuse_if_forked
from ._runtime import LOCK

__all__ = ["launch"]


def launch(kernel, *args):
    """Run a Taichi kernel under :data:`LOCK`, starting the runtime first if needed.

    The first call goes through Taichi (which checks the arguments, compiles or
    loads the kernel); it leaves a :class:`_FastLaunch` on the kernel that
    later calls with arguments of the same kinds use instead, skipping Taichi's
    Python-side argument handling.
    """
    refuse_if_forked()  # (before the lock: in a forked child it may be held by a thread that is gone)
    with LOCK:
        if _runtime._CLOSING:
            raise RuntimeError("the Taichi runtime was finalised: the interpreter is exiting")
        if _runtime._INFO is None:
            _runtime.init()
        fast = getattr(kernel, "_tikernels_fast", None)  # None: not tried yet; False: not eligible
        if fast and fast.accepts(args):
            return fast(args)
        ret = kernel(*args)
        if fast is None:
            kernel._tikernels_fast = _FastLaunch.build(kernel, args) or False
        return ret


def _address(a: np.ndarray) -> int:
    """``a.ctypes.data`` in a third of its time (~1 instead of ~3 us); read-only arrays, which
    ``from_buffer`` refuses, take the slow way."""
    try:
        return ctypes.addressof(ctypes.c_char.from_buffer(a))
    except (TypeError, ValueError):
        return a.ctypes.data


class _FastLaunch:
    """Launch one compiled instance of a Taichi kernel with what Taichi's ``Kernel.launch_kernel``
    does for C-contiguous NumPy arrays and Python ints / floats, and nothing else.

    :meth:`build` returns a plan only for kernels whose arguments are all such arrays and
    scalars and whose return value is none or one int / float; :meth:`accepts` checks that
    the arrays have the dtype, number of dimensions and element shape (the trailing
    dimensions of a vector-typed array) of the call the plan was built from
    (so the same compiled instance applies), are C-contiguous NumPy arrays, and that the
    scalars are ints / floats: anything else goes through Taichi.  Values are not
    range-checked here: every public function validates its inputs before launching.

    One launch context is kept and reused (calls are serialised by :data:`LOCK`): an
    argument equal to the one set at the previous launch (an array at the same address with
    the same size and shape, a scalar of the same value) is not set again.  Setting an array
    costs ~5 us, a scalar ~1 us (docs/studies/runtime-fast-launch.md), so every argument a
    kernel takes costs Python-side time at each launch whose value changed.
    """

    __slots__ = ("t_kernel", "kinds", "arrays", "ret", "compiled", "ctx", "last")

    def __init__(self, t_kernel, kinds, arrays, ret):
        self.t_kernel = t_kernel
        self.kinds = kinds  # per argument: ("array", element_dims) or ("int" | "uint" | "float",)
        self.arrays = arrays  # per argument: (dtype, ndim, element shape) or None
        self.ret = ret  # None, "int" or "float"
        self.compiled = None  # (program, its compiled kernel data), looked up at the first call
        self.ctx = None  # the launch context, made at the first call and reused
        self.last = [None] * len(kinds)  # per argument: what the context holds

    @classmethod
    def build(cls, kernel, args):
        from taichi.lang.enums import Layout
        from taichi.lang.util import cook_dtype
        from taichi.types import ndarray_type, primitive_types
        from taichi.types.utils import is_signed

        primal = getattr(kernel, "_primal", None)
        if primal is None or primal.has_print or len(args) != len(primal.arguments):
            return None
        kinds, arrays = [], []
        for a, spec in zip(args, primal.arguments):
            needed = spec.annotation
            if isinstance(needed, ndarray_type.NdarrayType):
                if type(a) is not np.ndarray or needed.layout != Layout.AOS:
                    return None
                dt = needed.dtype
                kinds.append(("array", 0 if dt is None or id(dt) in primitive_types.type_ids else dt.ndim))
                edim = kinds[-1][1]
                arrays.append((a.dtype, a.ndim, a.shape[a.ndim - edim :]))
            elif id(needed) in primitive_types.integer_type_ids:
                kinds.append(("int" if is_signed(cook_dtype(needed)) else "uint",))
                arrays.append(None)
            elif id(needed) in primitive_types.real_type_ids:
                kinds.append(("float",))
                arrays.append(None)
            else:
                return None
        ret = None
        if primal.return_type is not None:
            rt = primal.return_type
            if len(rt) != 1:
                return None
            if rt[0] in primitive_types.integer_types and is_signed(cook_dtype(rt[0])):
                ret = "int"
            elif rt[0] in primitive_types.real_types:
                ret = "float"
            else:
                return None
        key = primal.ensure_compiled(*args)
        return cls(primal.compiled_kernels[key], tuple(kinds), tuple(arrays), ret)

    def accepts(self, args) -> bool:
        if len(args) != len(self.kinds):
            return False
        for a, kind, arr in zip(args, self.kinds, self.arrays):
            if arr is not None:
                if (type(a) is not np.ndarray or a.dtype != arr[0] or a.ndim != arr[1]
                        or not a.flags.c_contiguous or a.shape[a.ndim - len(arr[2]) :] != arr[2]):
                    return False
            elif kind[0] == "float":
                if not isinstance(a, (int, float)) or isinstance(a, bool):
                    return False
            elif type(a) is not int:
                return False
        return True

    def __call__(self, args):
        if self.compiled is None:
            from taichi.lang import impl

            prog = impl.get_runtime().prog  # one program per process (see init): both stay valid
            self.compiled = (prog, prog.compile_kernel(prog.config(), prog.get_device_caps(), self.t_kernel))
        prog, compiled = self.compiled
        if self.ctx is None:
            self.ctx = self.t_kernel.make_launch_context()
        ctx, last = self.ctx, self.last
        for i, (a, kind) in enumerate(zip(args, self.kinds)):
            k = kind[0]
            if k == "array":
                held = (_address(a), a.nbytes, a.shape)
                if held != last[i]:
                    ctx.set_arg_external_array_with_shape((i,), held[0], held[1],
                                                          a.shape[: a.ndim - kind[1]] if kind[1] else a.shape, 0)
                    last[i] = held
            else:
                held = (type(a), a)
                if held != last[i]:
                    if k == "int":
                        ctx.set_arg_int((i,), a)
                    elif k == "uint":
                        ctx.set_arg_uint((i,), a)
                    else:
                        ctx.set_arg_float((i,), float(a))
                    last[i] = held
        prog.launch_kernel(compiled, ctx)
        if self.ret is None:
            return None
        # (taichi's runtime_ops.sync() also re-materializes root fields: nothing to do after a launch)
        prog.synchronize()
        return ctx.get_struct_ret_int((0,)) if self.ret == "int" else ctx.get_struct_ret_float((0,))

"""Patches of Taichi 1.7.4's Python front end that make a process's first launches cheaper.

Taichi's front end (the AST transform of every ``@ti.kernel`` and of each
``ti.func`` call site) runs at a process's first launch of each kernel even
when the offline cache holds the compiled code, and it spends much of that
time in ``inspect`` and ``textwrap``.  :func:`_faster_frontend` (applied once
by :func:`tikernels._runtime.ti_module` after ``import taichi``) and
:func:`_fast_getframeinfo` (around that import) replace those look-ups with
equivalent direct ones; ``tests/test_runtime.py`` checks them against
``inspect`` on our kernel modules.  Nothing here imports taichi at module
import time.  What they save: docs/studies/runtime-frontend.md.
"""

from __future__ import annotations

import contextlib
import functools
import linecache
import sys
import textwrap
import types


def _frame_line(frame) -> str:
    """The source line a frame is executing ('' if unknown), as ``inspect.getframeinfo`` finds it."""
    return linecache.getline(frame.f_code.co_filename, frame.f_lineno, frame.f_globals)


@contextlib.contextmanager
def _fast_getframeinfo():
    """While taichi is imported: ``inspect.getframeinfo(frame)`` reads the frame's one line
    through linecache.  Each ``@ti.kernel`` / ``@ti.func`` taichi defines at import asks it
    for the decorating frame's line (``kernel_impl._inside_class``), and the standard one
    scans ``sys.modules`` for the frame's module every time (import time: see
    docs/studies/runtime-frontend.md)."""
    import inspect

    orig = inspect.getframeinfo

    def getframeinfo(frame, context=1):
        if context != 1 or not inspect.isframe(frame):
            return orig(frame, context)
        line = _frame_line(frame)
        return inspect.Traceback(frame.f_code.co_filename, frame.f_lineno, frame.f_code.co_name,
                                 [line] if line else None, 0 if line else None)

    inspect.getframeinfo = getframeinfo
    try:
        yield
    finally:
        inspect.getframeinfo = orig


def _faster_frontend():
    """Make Taichi's Python front end cheaper; it runs at a process's first launch of each kernel
    even when the offline cache holds the kernel's compiled code (the first ``detect()``'s
    time: docs/studies/runtime-frontend.md).  Taichi 1.7.4 is its final release, so these
    patches of its internals stay valid.

    * The debug string Taichi attaches to every AST node, used only in error messages, was a
      caret-underlined, text-wrapped source excerpt; now file, line and function.
    * Taichi looks up a ``ti.func``'s source again at each call site through ``inspect`` (which
      scans ``sys.modules`` every time); the source of a code object does not change: memoised.
      A function's lines end where its code positions (or its file's syntax tree) say
      (:func:`_block_lines`) rather than where ``inspect``'s tokenizer finds, and each line's
      ``textwrap.fill(line, tabsize=4, width=9999)`` is its right-stripped self when it is
      shorter and holds no tab or other special whitespace (:func:`_fill`).
    * Every ``@ti.kernel`` asks ``inspect.getframeinfo`` for the decorating frame's source line
      (is it a class body?), which scans ``sys.modules`` too; the line is read directly.
    """
    from taichi.lang.ast import ast_transformer_utils as atu

    def get_pos_info(self, node):
        return f'File "{self.file}", line {node.lineno + self.lineno_offset}, in {self.func.func.__name__}:\n'

    atu.ASTTransformerContext.get_pos_info = get_pos_info

    from taichi.lang import kernel_impl

    kernel_impl.getsourcelines = _memo_by_code(_block_lines(kernel_impl.getsourcelines))
    kernel_impl.getsourcefile = _memo_by_code(kernel_impl.getsourcefile)
    kernel_impl.textwrap = types.SimpleNamespace(fill=_fill, dedent=textwrap.dedent)

    patterns = kernel_impl._KERNEL_CLASS_STACKFRAME_STMT_RES

    def _inside_class(level_of_class_stackframe):
        # what taichi's own does (is the decorated function's frame at a "class" / "@data_oriented"
        # line?), reading that one line through linecache instead of inspect.getframeinfo, which
        # scans sys.modules for the frame's module at every @ti.kernel
        try:
            line = _frame_line(sys._getframe(level_of_class_stackframe)).strip()
        except ValueError:  # no frame that deep
            return False
        return any(p.match(line) for p in patterns)

    kernel_impl._inside_class = _inside_class


def _fill(text, **kw):
    """``textwrap.fill(text, **kw)``; for Taichi's ``tabsize=4, width=9999`` on a source line shorter
    than the width with no tab or other whitespace but spaces (and its final newline), that is the
    line right-stripped."""
    line = text[:-1] if text.endswith("\n") else text
    if kw == _FILL_KW and len(line) < 9999 and not any(c in line for c in "\t\n\v\f\r"):
        return line.rstrip(" ")
    return textwrap.fill(text, **kw)


_FILL_KW = {"tabsize": 4, "width": 9999}


def _last_line(code) -> "int | None":
    """Last source line of a function's code: the largest line any of its instructions (or of the
    functions defined in it) spans (``co_positions``, Python 3.11+; None before)."""
    positions = getattr(code, "co_positions", None)
    if positions is None:
        return None
    ends = [end for _, end, _, _ in positions() if end is not None]
    ends += [_last_line(c) or 0 for c in code.co_consts if isinstance(c, types.CodeType)]
    return max(ends, default=None)


@functools.lru_cache(maxsize=None)
def _block_ends(filename: str) -> dict:
    """First line (of its first decorator, as ``co_firstlineno``) -> last line of every function
    defined in ``filename``, from its syntax tree; empty if the file cannot be read or parsed."""
    import ast

    try:
        tree = ast.parse("".join(linecache.getlines(filename)))
    except (SyntaxError, ValueError):
        return {}
    ends = {}
    todo = list(tree.body)  # statements only (functions are statements): a tenth of ast.walk's nodes
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            first = node.decorator_list[0].lineno if node.decorator_list else node.lineno
            ends[first] = node.end_lineno
        for field in ("body", "orelse", "finalbody", "handlers", "cases"):
            todo.extend(getattr(node, field, ()))
    return ends


def _block_lines(fallback):
    """``getsourcelines(function)`` as ``(lines, first line number)``, the last line from the code
    object (:func:`_last_line`) or else the file's syntax tree (:func:`_block_ends`): the lines
    ``inspect`` returns but for comment lines after the last statement, which Taichi does not
    read (it parses the lines into a tree); ``fallback`` for anything else."""

    def getsourcelines(obj):
        code = getattr(obj, "__code__", None)
        if code is not None:
            end = _last_line(code) or _block_ends(code.co_filename).get(code.co_firstlineno)
            lines = linecache.getlines(code.co_filename)
            if end is not None and code.co_firstlineno <= end <= len(lines):
                return lines[code.co_firstlineno - 1 : end], code.co_firstlineno
        return fallback(obj)

    return getsourcelines


def _memo_by_code(fn):
    cache = {}

    @functools.wraps(fn)
    def wrapper(obj):
        key = getattr(obj, "__code__", None)
        if key is None:
            return fn(obj)
        if key not in cache:
            cache[key] = fn(obj)
        return cache[key]

    return wrapper


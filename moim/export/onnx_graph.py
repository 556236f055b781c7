"""A JAX function of one array as an ONNX graph, traced: what the function computes is what
the graph computes.

:func:`to_onnx` traces ``fn`` with :func:`jax.make_jaxpr`, drops the equations the output
does not need (Brax's policy head also computes the action distribution's scale), inlines
nested calls (``jit``, ``custom_jvp_call``, ...) and writes one ONNX node per JAX primitive.
Closed-over arrays (the network's parameters) become initializers. A primitive without a
translation is an error naming it, never a silently different graph.

Why not jax2onnx: it traces the same way, but its dependencies pin orbax-checkpoint below the
version Brax brings and pull protobuf 7, which MediaPipe (the ``video`` extra) cannot import;
the few primitives a Brax MLP uses are translated here instead (``tests/test_deploy.py``
checks that ONNX and JAX actions agree to 1e-5).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from moim.errors import MoimError

OPSET = 17  # onnxruntime 1.31 runs up to opset 23; 17 is read by every runtime of the last years

_UNARY = {
    "neg": "Neg",
    "exp": "Exp",
    "log": "Log",
    "tanh": "Tanh",
    "logistic": "Sigmoid",
    "abs": "Abs",
    "sqrt": "Sqrt",
    "sign": "Sign",
    "erf": "Erf",
    "floor": "Floor",
    "ceil": "Ceil",
    "copy": "Identity",
    "copy_p": "Identity",
}
_BINARY = {
    "add": "Add",
    "add_any": "Add",
    "sub": "Sub",
    "mul": "Mul",
    "div": "Div",
    "max": "Max",
    "min": "Min",
    "pow": "Pow",
    "gt": "Greater",
    "lt": "Less",
    "ge": "GreaterOrEqual",
    "le": "LessOrEqual",
    "eq": "Equal",
}
# parameters under which call-like primitives keep their body
_CALL_PARAMS = ("jaxpr", "call_jaxpr", "fun_jaxpr")


class ExportError(MoimError):
    """The function cannot be written as ONNX (a primitive without a translation)."""


def to_onnx(
    fn: Callable[[Any], Any],
    example: np.ndarray,
    *,
    input_name: str = "input",
    output_name: str = "output",
    doc: str = "",
):
    """``fn(x) -> y`` (one float32 array in, one out) as an ``onnx.ModelProto`` with input
    ``input_name`` of ``example``'s shape and output ``output_name``."""
    import jax
    import onnx
    from onnx import TensorProto, helper

    closed = jax.make_jaxpr(fn)(np.asarray(example, np.float32))
    jaxpr = closed.jaxpr
    if len(jaxpr.invars) != 1 or len(jaxpr.outvars) != 1:
        raise ExportError("to_onnx takes a function of one array returning one array")
    g = _Graph()
    env: dict[Any, str] = {
        v: g.const(np.asarray(c)) for v, c in zip(jaxpr.constvars, closed.consts, strict=True)
    }
    env[jaxpr.invars[0]] = input_name
    _emit(g, jaxpr, env)
    out = jaxpr.outvars[0]
    g.node("Identity", [g.read(env, out)], [output_name])
    shape_in = list(np.shape(example))
    shape_out = list(out.aval.shape)
    graph = helper.make_graph(
        g.nodes,
        "moim_policy",
        [helper.make_tensor_value_info(input_name, TensorProto.FLOAT, shape_in)],
        [helper.make_tensor_value_info(output_name, TensorProto.FLOAT, shape_out)],
        initializer=g.initializers,
    )
    model = helper.make_model(
        graph,
        producer_name="moim",
        opset_imports=[helper.make_operatorsetid("", OPSET)],
        doc_string=doc,
    )
    model.ir_version = 8  # what opset 17 came with; newer runtimes read it
    onnx.checker.check_model(model, full_check=True)
    return model


class _Graph:
    """Nodes and initializers under construction, with fresh names."""

    def __init__(self) -> None:
        self.nodes: list[Any] = []
        self.initializers: list[Any] = []
        self._n = 0

    def name(self, hint: str = "t") -> str:
        self._n += 1
        return f"{hint}_{self._n}"

    def const(self, value: np.ndarray, hint: str = "c") -> str:
        from onnx import numpy_helper

        if value.dtype == np.float64:
            value = value.astype(np.float32)
        name = self.name(hint)
        self.initializers.append(numpy_helper.from_array(np.asarray(value), name))
        return name

    def ints(self, values) -> str:
        return self.const(np.asarray(values, np.int64), "i")

    def node(self, op: str, inputs: list[str], outputs: list[str] | None = None, **attrs) -> str:
        from onnx import helper

        outputs = outputs or [self.name(op.lower())]
        self.nodes.append(helper.make_node(op, inputs, outputs, **attrs))
        return outputs[0]

    def read(self, env: dict, var) -> str:
        """The ONNX name of a jaxpr variable or literal."""
        if _is_literal(var):
            return self.const(np.asarray(var.val, dtype=var.aval.dtype))
        return env[var]


def _is_literal(var) -> bool:
    from jax.extend.core import Literal

    return isinstance(var, Literal)


def _live(jaxpr) -> list:
    """The equations the outputs depend on, in order (dead code dropped)."""
    needed = {v for v in jaxpr.outvars if not _is_literal(v)}
    keep = []
    for eqn in reversed(jaxpr.eqns):
        if any(v in needed for v in eqn.outvars):
            keep.append(eqn)
            needed.update(v for v in eqn.invars if not _is_literal(v))
    return keep[::-1]


def _emit(g: _Graph, jaxpr, env: dict) -> None:
    for eqn in _live(jaxpr):
        prim = eqn.primitive.name
        ins = [g.read(env, v) for v in eqn.invars]
        outs = [g.name(prim) for _ in eqn.outvars]
        sub = next((eqn.params[k] for k in _CALL_PARAMS if k in eqn.params), None)
        if sub is not None:  # jit, custom_jvp_call, ...: inline the body
            inner = getattr(sub, "jaxpr", sub)
            consts = getattr(sub, "consts", ())
            local = {
                v: g.const(np.asarray(c)) for v, c in zip(inner.constvars, consts, strict=True)
            }
            local.update(zip(inner.invars, ins, strict=True))
            _emit(g, inner, local)
            outs = [g.read(local, v) for v in inner.outvars]
        else:
            _translate(g, prim, eqn, ins, outs)
        env.update(zip(eqn.outvars, outs, strict=True))


def _translate(g: _Graph, prim: str, eqn, ins: list[str], outs: list[str]) -> None:
    from onnx import helper

    p = eqn.params
    if prim in _UNARY:
        g.node(_UNARY[prim], ins, outs)
    elif prim in _BINARY:
        g.node(_BINARY[prim], ins, outs)
    elif prim == "ne":
        g.node("Not", [g.node("Equal", ins)], outs)
    elif prim == "rsqrt":
        g.node("Reciprocal", [g.node("Sqrt", ins)], outs)
    elif prim == "log1p":
        g.node("Log", [g.node("Add", [ins[0], g.const(np.ones((), np.float32))])], outs)
    elif prim == "square":
        g.node("Mul", [ins[0], ins[0]], outs)
    elif prim == "integer_pow":
        g.node("Pow", [ins[0], g.const(np.asarray(float(p["y"]), np.float32))], outs)
    elif prim == "dot_general":
        (lc, rc), (lb, rb) = p["dimension_numbers"]
        lhs, rhs = eqn.invars[0].aval, eqn.invars[1].aval
        if lb or rb or tuple(lc) != (lhs.ndim - 1,) or rhs.ndim != 2:
            raise ExportError(f"dot_general with dimension numbers {p['dimension_numbers']}")
        right = ins[1] if tuple(rc) == (0,) else g.node("Transpose", [ins[1]], perm=[1, 0])
        g.node("MatMul", [ins[0], right], outs)
    elif prim == "reshape":
        g.node("Reshape", [ins[0], g.ints(p["new_sizes"])], outs)
    elif prim == "broadcast_in_dim":
        shape, dims = tuple(p["shape"]), tuple(p["broadcast_dimensions"])
        src = eqn.invars[0].aval.shape
        aligned = [1] * len(shape)
        for d, n in zip(dims, src, strict=True):
            aligned[d] = n
        x = g.node("Reshape", [ins[0], g.ints(aligned)])
        g.node("Expand", [x, g.ints(shape)], outs)
    elif prim == "squeeze":
        g.node("Squeeze", [ins[0], g.ints(p["dimensions"])], outs)
    elif prim == "transpose":
        g.node("Transpose", ins, outs, perm=list(p["permutation"]))
    elif prim == "slice":
        starts, limits = p["start_indices"], p["limit_indices"]
        steps = p["strides"] or [1] * len(starts)
        axes = list(range(len(starts)))
        args = [ins[0], g.ints(starts), g.ints(limits), g.ints(axes), g.ints(steps)]
        g.node("Slice", args, outs)
    elif prim == "split":
        g.node("Split", [ins[0], g.ints(p["sizes"])], outs, axis=int(p["axis"]))
    elif prim == "concatenate":
        g.node("Concat", ins, outs, axis=int(p["dimension"]))
    elif prim == "convert_element_type":
        to = helper.np_dtype_to_tensor_dtype(np.dtype(p["new_dtype"]))
        g.node("Cast", ins, outs, to=int(to))
    elif prim in ("reduce_sum", "reduce_max", "reduce_min"):
        op = {"reduce_sum": "ReduceSum", "reduce_max": "ReduceMax", "reduce_min": "ReduceMin"}
        axes = list(p["axes"])
        if prim == "reduce_sum":  # opset 13+: axes as an input
            g.node("ReduceSum", [ins[0], g.ints(axes)], outs, keepdims=0)
        else:
            g.node(op[prim], ins, outs, axes=axes, keepdims=0)
    elif prim == "clamp":  # clamp(lo, x, hi)
        g.node("Min", [g.node("Max", [ins[1], ins[0]]), ins[2]], outs)
    elif prim == "select_n" and len(ins) == 3:  # select_n(pred, if_false, if_true)
        g.node("Where", [ins[0], ins[2], ins[1]], outs)
    else:
        raise ExportError(
            f"the JAX primitive {prim!r} has no ONNX translation in moim.export.onnx_graph"
        )

"""The bridge's step as an ONNX graph run by onnxruntime: the one-world actor converted from its jaxpr.

`export_onnx_act` traces the actor (the same `act(params, observation, state) -> (action, state)` that
`vital_jax.deploy.aot` serialises with `jax.export`) to a jaxpr and writes each of its equations as ONNX
operators (DIR/act.onnx, which policy.json names as parameters.act_onnx); `load_onnx_act` binds the policy's
parameters into the graph as initializers (so onnxruntime folds the weight layouts and pre-packs the
convolution and matmul weights once) and returns the step as a function of the observation and the ensembling
state. As with the jax.export artefact, the parameters are graph inputs in the file — read from the .npz
files and checked leaf by leaf there, never stored twice — and every input's name, shape and dtype is checked
against the artefact before the first call.

Why a converter of our own rather than jax2onnx: jax2onnx 0.17.1 pins orbax-checkpoint < 0.11.37 (this
project pins 0.12.13), replaces flax's `nn.max_pool` with a function that refuses its positional arguments,
and its graph of the paper network disagreed with the JAX actor by 5e-2 (README, "Deploying on the robot").
The actor needs about 35 primitives, each one or a few ONNX operators; the graph is opset 18, IR version 10.

Layout: the jaxpr is NHWC (flax), ONNX convolutions and pooling are NCHW, so each convolution and pooling
window is written between two Transposes; equations whose inputs are all constants (iota, the spatial-softmax
grids, the causal mask) are evaluated here and stored as constants.

Normalisation layers: flax's GroupNorm and LayerNorm trace to about 20 equations each, which onnxruntime would
run as separate passes over the activations. While the actor is traced for export they are intercepted
(`flax.linen.intercept_methods`) and traced as one equation each (`group_norm_p`, `layer_norm_p`, which JAX
evaluates and compiles as `group_norm_reference` / `layer_norm_reference`), written as ONNX
InstanceNormalization (over the groups) with the per-channel scale and bias, and LayerNormalization; their
Transposes then meet the convolutions' and onnxruntime cancels them, so the ResNet runs NCHW. They compute the
variance as the mean squared deviation where flax takes the mean square less the squared mean: equal to fp32
rounding (the tests hold them to flax's layers, and the graph to the JAX actor, at 1e-5).
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import jax
import jax.extend
import jax.numpy as jnp
import numpy as np
from flax import linen as nn
from jax.interpreters import mlir

from vital_jax.deploy.format import ExportError

ONNX_FILE = "act.onnx"
OPSET = 18
IR_VERSION = 10  # onnxruntime 1.31 reads IR versions up to 13; onnx 1.23 writes 14 unless told
FOLD_LIMIT = 4096  # constant equations with outputs up to this many elements are evaluated at conversion
INTRA_OP_THREADS = 2


def group_norm_reference(x, scale, bias, *, groups: int, epsilon: float):
    """GroupNorm of NHWC maps x (N, H, W, C) over `groups` groups of channels, as the ONNX graph computes it
    (the variance as the mean squared deviation), with per-channel scale and bias (C,)."""
    n, h, w, c = x.shape
    grouped = x.reshape(n, h, w, groups, c // groups)
    mean = grouped.mean(axis=(1, 2, 4), keepdims=True)
    variance = jnp.square(grouped - mean).mean(axis=(1, 2, 4), keepdims=True)
    return ((grouped - mean) * jax.lax.rsqrt(variance + epsilon)).reshape(x.shape) * scale + bias


def layer_norm_reference(x, scale, bias, *, epsilon: float):
    """LayerNorm of x (..., D) over its last axis, with scale and bias (D,), as the ONNX graph computes it."""
    mean = x.mean(axis=-1, keepdims=True)
    variance = jnp.square(x - mean).mean(axis=-1, keepdims=True)
    return (x - mean) * jax.lax.rsqrt(variance + epsilon) * scale + bias


# The two layers as one equation each, with their references as implementation and lowering: a jit of the
# actor that meets them (a trace cached while exporting) computes what the ONNX graph does.
group_norm_p = jax.extend.core.Primitive("onnx_group_norm")
layer_norm_p = jax.extend.core.Primitive("onnx_layer_norm")
for _primitive, _reference in ((group_norm_p, group_norm_reference), (layer_norm_p, layer_norm_reference)):
    _primitive.def_abstract_eval(lambda x, scale, bias, **_: jax.core.ShapedArray(x.shape, x.dtype))
    _primitive.def_impl(_reference)
    mlir.register_lowering(_primitive, mlir.lower_fun(_reference, multiple_results=False))


def _norm_as_one_equation(next_fun, args, kwargs, context):
    """A `flax.linen.intercept_methods` interceptor: GroupNorm (of NHWC maps) and LayerNorm (over the last
    axis), with scale and bias and float32 inputs, as one equation each; any other call runs as flax has it."""
    module = context.module
    if context.method_name != "__call__" or not isinstance(module, (nn.GroupNorm, nn.LayerNorm)):
        return next_fun(*args, **kwargs)
    x = args[0] if args else None
    common = (module.use_bias and module.use_scale and module.axis_name is None and not kwargs and len(args) == 1
              and getattr(x, "dtype", None) == np.float32)
    if isinstance(module, nn.GroupNorm) and common and x.ndim == 4 and module.group_size is None \
            and module.reduction_axes is None and module.num_groups and x.shape[-1] % module.num_groups == 0:
        params = module.variables["params"]
        return group_norm_p.bind(x, params["scale"], params["bias"], groups=module.num_groups,
                                 epsilon=float(module.epsilon))
    if isinstance(module, nn.LayerNorm) and common and module.reduction_axes in (-1, (-1,)) \
            and module.feature_axes in (-1, (-1,)):
        params = module.variables["params"]
        return layer_norm_p.bind(x, params["scale"], params["bias"], epsilon=float(module.epsilon))
    return next_fun(*args, **kwargs)


def _group_norm(g: "_Graph", eqn, x: str, scale, bias) -> str:
    n, h, w, c = eqn.invars[0].aval.shape
    groups = eqn.params["groups"]
    grouped = g.node("Reshape", [_to_nchw(g, x), g.ints([n, groups, -1])])
    normalised = g.node("InstanceNormalization", [grouped, np.ones(groups, np.float32),
                                                  np.zeros(groups, np.float32)], epsilon=eqn.params["epsilon"])
    per_channel = g.ints([c, 1, 1])
    y = g.node("Add", [g.node("Mul", [g.node("Reshape", [normalised, g.ints([n, c, h, w])]),
                                      g.node("Reshape", [scale, per_channel])]),
                       g.node("Reshape", [bias, per_channel])])
    return _to_nhwc(g, y)


def _onnx():
    try:
        import onnx
    except ImportError:
        raise ImportError("the ONNX artefact needs the `onnx` extra: pip install -e '.[onnx]'") from None
    return onnx


def _leaf_names(tree, prefix: str) -> list[str]:
    """'prefix/a/b/c' for every leaf of `tree`, in `jax.tree.leaves` order (dict keys, attribute names, indices)."""
    def key(k):
        return str(getattr(k, "key", getattr(k, "name", getattr(k, "idx", k))))
    return ["/".join([prefix] + [key(k) for k in path]) for path, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]


class _Graph:
    """ONNX nodes and initializers written while walking a jaxpr; values are ONNX names or numpy constants."""

    def __init__(self, onnx):
        self.onnx, self.helper = onnx, onnx.helper
        self.nodes, self.initializers, self.count = [], [], 0

    def name(self, hint: str) -> str:
        self.count += 1
        return f"{hint}_{self.count}"

    def const(self, value: np.ndarray) -> str:
        name = self.name("const")
        self.initializers.append(self.onnx.numpy_helper.from_array(np.asarray(value), name))
        return name

    def ints(self, values) -> str:
        return self.const(np.asarray(values, np.int64))

    def node(self, op: str, inputs: list, **attributes) -> str:
        out = self.name(op.lower())
        inputs = [self.const(x) if isinstance(x, np.ndarray) else x for x in inputs]
        self.nodes.append(self.helper.make_node(op, inputs, [out], **attributes))
        return out


def _dtype_proto(onnx, dtype) -> int:
    return onnx.helper.np_dtype_to_tensor_dtype(np.dtype(dtype))


_ELEMENTWISE = {"add": "Add", "sub": "Sub", "mul": "Mul", "div": "Div", "max": "Max", "min": "Min",
                "exp": "Exp", "log": "Log", "tanh": "Tanh", "logistic": "Sigmoid", "sqrt": "Sqrt", "neg": "Neg",
                "abs": "Abs", "erf": "Erf", "eq": "Equal", "lt": "Less", "gt": "Greater", "le": "LessOrEqual",
                "ge": "GreaterOrEqual", "and": "And", "or": "Or", "not": "Not", "pow": "Pow"}
_IDENTITY = ("stop_gradient", "copy", "copy_p", "optimization_barrier")
_INLINED = {"jit": "jaxpr", "pjit": "jaxpr", "custom_jvp_call": "call_jaxpr", "custom_vjp_call": "call_jaxpr",
            "closed_call": "call_jaxpr"}


def _to_nchw(g: _Graph, x: str) -> str:
    return g.node("Transpose", [x], perm=[0, 3, 1, 2])


def _to_nhwc(g: _Graph, x: str) -> str:
    return g.node("Transpose", [x], perm=[0, 2, 3, 1])


def _conv(g: _Graph, eqn, lhs: str, rhs) -> str:
    p = eqn.params
    numbers = p["dimension_numbers"]
    if (tuple(numbers.lhs_spec), tuple(numbers.rhs_spec), tuple(numbers.out_spec)) != ((0, 3, 1, 2), (3, 2, 0, 1),
                                                                                        (0, 3, 1, 2)):
        raise ExportError(f"ONNX export: conv_general_dilated with dimension numbers {numbers}; only NHWC / HWIO "
                          f"(flax's) is converted")
    if tuple(p["lhs_dilation"]) != (1, 1) or p["batch_group_count"] != 1:
        raise ExportError("ONNX export: transposed or batch-grouped convolutions are not converted")
    kernel = g.node("Transpose", [rhs], perm=[3, 2, 0, 1])  # HWIO -> OIHW, folded once the weights are bound
    (top, bottom), (left, right) = p["padding"]
    out = g.node("Conv", [_to_nchw(g, lhs), kernel], strides=list(p["window_strides"]),
                 dilations=list(p["rhs_dilation"]), pads=[top, left, bottom, right], group=p["feature_group_count"],
                 kernel_shape=list(eqn.invars[1].aval.shape[:2]))
    return _to_nhwc(g, out)


def _max_pool(g: _Graph, eqn, x: str) -> str:
    p = eqn.params
    window, strides, padding = p["window_dimensions"], p["window_strides"], p["padding"]
    if (len(window) != 4 or window[0] != 1 or window[3] != 1 or strides[0] != 1 or strides[3] != 1
            or any(padding[i] != (0, 0) for i in (0, 3)) or set(p["base_dilation"]) != {1}
            or set(p["window_dilation"]) != {1}):
        raise ExportError(f"ONNX export: reduce_window_max {p}; only a spatial NHWC window is converted")
    (top, bottom), (left, right) = padding[1], padding[2]
    # ONNX MaxPool ignores its padding, as a -inf padded window of XLA does.
    out = g.node("MaxPool", [_to_nchw(g, x)], kernel_shape=list(window[1:3]), strides=list(strides[1:3]),
                 pads=[top, left, bottom, right])
    return _to_nhwc(g, out)


def _dot_general(g: _Graph, eqn, lhs: str, rhs) -> str:
    (lc, rc), (lb, rb) = eqn.params["dimension_numbers"]
    ls, rs = eqn.invars[0].aval.shape, eqn.invars[1].aval.shape
    lf = [d for d in range(len(ls)) if d not in lc and d not in lb]
    rf = [d for d in range(len(rs)) if d not in rc and d not in rb]
    if not lb and len(rs) == 2 and tuple(rc) == (0,) and tuple(lc) == (len(ls) - 1,):
        return g.node("MatMul", [lhs, rhs])  # a Dense layer: (..., D) @ (D, F)
    size = lambda shape, dims: int(np.prod([shape[d] for d in dims], dtype=np.int64))  # noqa: E731
    batch, contract = size(ls, lb), size(ls, lc)
    lhs3 = g.node("Reshape", [g.node("Transpose", [lhs], perm=list(lb) + lf + list(lc)),
                              g.ints([batch, size(ls, lf), contract])])
    rhs3 = g.node("Reshape", [g.node("Transpose", [rhs], perm=list(rb) + list(rc) + rf),
                              g.ints([batch, contract, size(rs, rf)])])
    return g.node("Reshape", [g.node("MatMul", [lhs3, rhs3]), g.ints(eqn.outvars[0].aval.shape)])


def _gather(g: _Graph, eqn, operand: str, indices) -> str:
    """The gathers of advanced integer indexing with constant indices, x[..., i, j, ...] (every indexed axis
    collapsed, the others taken whole): the indexed axes moved to the front, ONNX GatherND, the result's axes
    put where XLA's `offset_dims` say."""
    numbers, sizes = eqn.params["dimension_numbers"], eqn.params["slice_sizes"]
    operand_shape = eqn.invars[0].aval.shape
    indexed = [int(d) for d in numbers.start_index_map]
    kept = [d for d in range(len(operand_shape)) if d not in indexed]
    if (sorted(int(d) for d in numbers.collapsed_slice_dims) != sorted(indexed) or numbers.operand_batching_dims
            or any(sizes[d] != operand_shape[d] for d in kept) or not isinstance(indices, np.ndarray)):
        raise ExportError(f"ONNX export: gather {numbers} with slice sizes {sizes}; only constant x[..., i, j, ...] "
                          f"indexing is converted")
    if np.any(indices < 0) or np.any(indices >= np.asarray([operand_shape[d] for d in indexed])):
        raise ExportError(f"ONNX export: gather indices out of bounds for {operand_shape}")
    gathered = g.node("GatherND", [g.node("Transpose", [operand], perm=indexed + kept), indices.astype(np.int64)])
    # GatherND gives (index batch..., kept...); XLA puts the kept axes at offset_dims, the batch axes elsewhere.
    offset = [int(d) for d in eqn.params["dimension_numbers"].offset_dims]
    rank, batch = len(eqn.outvars[0].aval.shape), indices.ndim - 1
    perm, next_batch = [], 0
    for d in range(rank):
        if d in offset:
            perm.append(batch + offset.index(d))
        else:
            perm.append(next_batch)
            next_batch += 1
    return g.node("Transpose", [gathered], perm=perm) if perm != list(range(rank)) else gathered


def _broadcast_in_dim(g: _Graph, eqn, x) -> str:
    shape, dims = eqn.params["shape"], eqn.params["broadcast_dimensions"]
    operand = eqn.invars[0].aval.shape
    aligned = [1] * len(shape)
    for d, size in zip(dims, operand):
        aligned[d] = size
    return g.node("Expand", [g.node("Reshape", [x, g.ints(aligned)]), g.ints(shape)])


def _equation(g: _Graph, eqn, ins: list) -> str:
    """The ONNX name of `eqn`'s one output, from its inputs (ONNX names or numpy constants)."""
    name, p = eqn.primitive.name, eqn.params
    if name in _ELEMENTWISE:
        return g.node(_ELEMENTWISE[name], ins)
    if name in _IDENTITY:
        return g.node("Identity", ins)
    if name == "ne":
        return g.node("Not", [g.node("Equal", ins)])
    if name == "square":
        return g.node("Mul", [ins[0], ins[0]])
    if name == "rsqrt":
        return g.node("Reciprocal", [g.node("Sqrt", ins)])
    if name == "integer_pow":
        if p["y"] in (2, 3):
            square = g.node("Mul", [ins[0], ins[0]])
            return square if p["y"] == 2 else g.node("Mul", [square, ins[0]])
        return g.node("Pow", [ins[0], np.asarray(p["y"], eqn.invars[0].aval.dtype)])
    if name == "convert_element_type":
        return g.node("Cast", ins, to=_dtype_proto(g.onnx, p["new_dtype"]))
    if name == "reshape":
        return g.node("Reshape", [ins[0], g.ints(p["new_sizes"])])
    if name == "squeeze":
        return g.node("Squeeze", [ins[0], g.ints(p["dimensions"])])
    if name == "expand_dims":
        return g.node("Unsqueeze", [ins[0], g.ints(p["dimensions"])])
    if name == "broadcast_in_dim":
        return _broadcast_in_dim(g, eqn, ins[0])
    if name == "transpose":
        return g.node("Transpose", ins, perm=list(p["permutation"]))
    if name == "concatenate":
        return g.node("Concat", ins, axis=p["dimension"])
    if name == "stack":
        return g.node("Concat", [g.node("Unsqueeze", [x, g.ints([p["axis"]])]) for x in ins], axis=p["axis"])
    if name in ("reduce_sum", "reduce_max", "reduce_min"):
        op = {"reduce_sum": "ReduceSum", "reduce_max": "ReduceMax", "reduce_min": "ReduceMin"}[name]
        return g.node(op, [ins[0], g.ints(p["axes"])], keepdims=0)
    if name == "select_n":
        if len(ins) != 3 or eqn.invars[0].aval.dtype != np.bool_:
            raise ExportError("ONNX export: select_n is converted for a boolean predicate and two cases only")
        return g.node("Where", [ins[0], ins[2], ins[1]])  # select_n(p, a, b) is b where p
    if name == "slice":
        starts, limits = p["start_indices"], p["limit_indices"]
        steps = p["strides"] or (1,) * len(starts)
        axes = list(range(len(starts)))
        return g.node("Slice", [ins[0], g.ints(starts), g.ints(limits), g.ints(axes), g.ints(steps)])
    if name == "rev":
        dims = list(p["dimensions"])
        big = np.iinfo(np.int64).max
        return g.node("Slice", [ins[0], g.ints([-1] * len(dims)), g.ints([-big] * len(dims)), g.ints(dims),
                                g.ints([-1] * len(dims))])
    if name == "cumsum":
        return g.node("CumSum", [ins[0], g.ints(p["axis"])], reverse=int(p["reverse"]))
    if name == "conv_general_dilated":
        return _conv(g, eqn, *ins)
    if name == "reduce_window_max":
        return _max_pool(g, eqn, ins[0])
    if name == "dot_general":
        return _dot_general(g, eqn, *ins)
    if name == "gather":
        return _gather(g, eqn, *ins)
    if name == "onnx_group_norm":
        return _group_norm(g, eqn, *ins)
    if name == "onnx_layer_norm":
        return g.node("LayerNormalization", ins, axis=-1, epsilon=eqn.params["epsilon"])
    raise ExportError(f"ONNX export: the primitive {name!r} has no conversion (vital_jax.deploy.onnx_act)")


def _walk(g: _Graph, jaxpr, consts: list, ins: list) -> list:
    """Writes `jaxpr`'s equations; `ins` are its inputs' values (ONNX names or numpy); returns its outputs'."""
    env = {}

    def read(var):
        if isinstance(var, jax.extend.core.Literal):
            return np.asarray(var.val, var.aval.dtype)
        return env[var]

    for var, value in zip(jaxpr.constvars, consts):
        env[var] = np.asarray(value)
    for var, value in zip(jaxpr.invars, ins):
        env[var] = value
    for eqn in jaxpr.eqns:
        values = [read(v) for v in eqn.invars]
        name = eqn.primitive.name
        if name in _INLINED:
            closed = eqn.params[_INLINED[name]]
            outs = _walk(g, closed.jaxpr, closed.consts, values)
        elif all(isinstance(v, np.ndarray) for v in values) and all(
                np.prod(v.aval.shape) <= FOLD_LIMIT for v in eqn.outvars):
            result = eqn.primitive.bind(*values, **eqn.params)
            outs = [np.asarray(r) for r in (result if eqn.primitive.multiple_results else [result])]
        elif eqn.primitive.multiple_results or len(eqn.outvars) != 1:
            raise ExportError(f"ONNX export: the primitive {name!r} (several outputs) has no conversion")
        else:
            outs = [_equation(g, eqn, values)]
        for var, value in zip(eqn.outvars, outs):
            env[var] = value
    return [read(v) for v in jaxpr.outvars]


def export_onnx_act(act: Callable, params, observation: dict, state) -> bytes:
    """The ONNX model (serialised bytes) of `act(params, observation, state) -> (action, state)` for arguments
    shaped like these (arrays or ShapeDtypeStructs). Graph inputs are named 'params/...', 'observation/...' and
    'state/...' by the leaves' tree paths; outputs are 'action' and 'next_state/...'. ExportError names a
    primitive the converter does not know."""
    onnx = _onnx()
    args = (params, observation, state)
    names = _leaf_names(params, "params") + _leaf_names(observation, "observation") + _leaf_names(state, "state")
    # A fresh function: jax caches traces by function, and this one must not serve a later jit of `act`.
    with nn.intercept_methods(_norm_as_one_equation):
        closed = jax.make_jaxpr(lambda *a: act(*a))(*args)
    g = _Graph(onnx)
    outs = _walk(g, closed.jaxpr, closed.consts, names)
    in_avals = closed.in_avals
    out_names = ["action"] + _leaf_names(state, "next_state")
    if len(outs) != len(out_names):
        raise ExportError(f"ONNX export: the actor returned {len(outs)} arrays, (action, state) has {len(out_names)}")
    for value, out in zip(outs, out_names):
        g.nodes.append(onnx.helper.make_node("Identity", [g.const(value) if isinstance(value, np.ndarray) else value],
                                             [out]))

    def info(name, aval):
        return onnx.helper.make_tensor_value_info(name, _dtype_proto(onnx, aval.dtype), list(aval.shape))

    graph = onnx.helper.make_graph(g.nodes, "vital_jax_act", [info(n, a) for n, a in zip(names, in_avals)],
                                   [info(n, v.aval) for n, v in zip(out_names, closed.jaxpr.outvars)],
                                   g.initializers)
    model = onnx.helper.make_model(graph, opset_imports=[onnx.helper.make_opsetid("", OPSET)],
                                   ir_version=IR_VERSION, producer_name="vital_jax")
    onnx.checker.check_model(model)
    return model.SerializeToString()


def session_options(threads: int = INTRA_OP_THREADS):
    """onnxruntime's options for the bridge: all graph optimisations, sequential execution, `threads` intra-op
    threads (this machine's 2 cores) that sleep rather than spin between calls: on 2 cores shared with other
    work, spinning threads took the paper preset from 39 to 72 ms a call (load 8; README)."""
    import onnxruntime as ort
    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.intra_op_num_threads, options.inter_op_num_threads = threads, 1
    options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    options.log_severity_level = 3  # no warnings about initializers the optimiser dropped
    return options


def load_onnx_act(path: Path, params, observation: dict, state, threads: int = INTRA_OP_THREADS) -> Callable:
    """`step(observation, state) -> (action, state)` of an artefact written by `export_onnx_act`, run by
    onnxruntime on the CPU (`threads` intra-op threads) with `params` (the policy's parameter tree, numpy or
    jax arrays) bound into the graph; `observation` and `state` are examples (arrays or ShapeDtypeStructs) of
    what it will be called with. ExportError when the file is unreadable or was converted for other inputs."""
    onnx = _onnx()
    try:
        import onnxruntime as ort
    except ImportError:
        raise ImportError("the ONNX artefact runs on onnxruntime: pip install -e '.[onnx]'") from None
    path = Path(path)
    try:
        model = onnx.load_model_from_string(path.read_bytes())
        onnx.checker.check_model(model)
    except Exception as error:  # noqa: BLE001 — protobuf and the checker raise several kinds on bad bytes
        raise ExportError(f"{path}: not a readable ONNX artefact ({type(error).__name__}: {error})") from None
    leaves = jax.tree.leaves((params, observation, state))
    names = _leaf_names(params, "params") + _leaf_names(observation, "observation") + _leaf_names(state, "state")
    expected = {i.name: (tuple(d.dim_value for d in i.type.tensor_type.shape.dim),
                         onnx.helper.tensor_dtype_to_np_dtype(i.type.tensor_type.elem_type)) for i in model.graph.input}
    got = {n: (tuple(np.shape(x)), np.dtype(x.dtype)) for n, x in zip(names, leaves)}
    if expected != got:
        first = next((n for n in names if expected.get(n) != got[n]), None) or next(n for n in expected if n not in got)
        raise ExportError(f"{path}: converted for {len(expected)} inputs, the policy has {len(got)}; input {first!r} "
                          f"is {expected.get(first)} there, {got.get(first)} here")
    n_params = len(jax.tree.leaves(params))
    bound = set()
    for name, value in zip(names[:n_params], jax.tree.leaves(jax.device_get(params))):
        model.graph.initializer.append(onnx.numpy_helper.from_array(np.asarray(value), name))
        bound.add(name)
    inputs = [i for i in model.graph.input if i.name not in bound]
    del model.graph.input[:]
    model.graph.input.extend(inputs)
    session = ort.InferenceSession(model.SerializeToString(), session_options(threads),
                                   providers=["CPUExecutionProvider"])
    feeds, outputs = names[n_params:], [o.name for o in session.get_outputs()]
    state_def = jax.tree.structure(state)

    def step(observation, state):
        out = session.run(outputs, dict(zip(feeds, (np.asarray(x) for x in jax.tree.leaves((observation, state))))))
        return out[0], jax.tree.unflatten(state_def, out[1:])

    return step

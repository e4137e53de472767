"""Model FLOPs counted from the jaxpr: matmuls (``dot_general``) and convolutions.

An independent count for MFU, beside XLA's cost analysis (which, on GPU, undercounts fused
convolutions). A multiply-add is 2 FLOPs; elementwise work, softmax and norms are left out
(the usual MFU convention). Sub-jaxprs (jit, scan x length, remat, custom_vjp, cond: the
largest branch, a Pallas kernel x its grid, padded blocks included) are walked. For
training: ``train_flops = 3 x forward`` (the backward pass costs twice the forward's
matmuls).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
from jax.extend import core as jcore


def _dot_flops(eqn) -> float:
    (lc, rc), (lb, rb) = eqn.params["dimension_numbers"]
    a, b = (v.aval.shape for v in eqn.invars)
    batch = math.prod(a[i] for i in lb)
    contract = math.prod(a[i] for i in lc)
    free_a = math.prod(d for i, d in enumerate(a) if i not in lc and i not in lb)
    free_b = math.prod(d for i, d in enumerate(b) if i not in rc and i not in rb)
    return 2.0 * batch * contract * free_a * free_b


def _conv_flops(eqn) -> float:
    lhs, rhs = (v.aval.shape for v in eqn.invars)
    out = eqn.outvars[0].aval.shape
    dn = eqn.params["dimension_numbers"]
    # rhs spec: (out feature dim, in feature dim, spatial...)
    rhs_spec = dn.rhs_spec
    k_in = rhs[rhs_spec[1]]
    k_spatial = math.prod(rhs[i] for i in rhs_spec[2:])
    return 2.0 * math.prod(out) * k_in * k_spatial


def _subjaxprs(eqn):
    """(jaxpr, multiplicity) pairs inside ``eqn``."""
    p = eqn.params
    if eqn.primitive.name == "scan":
        yield p["jaxpr"].jaxpr, p["length"]
        return
    if eqn.primitive.name == "cond":
        best = max(p["branches"], key=lambda br: jaxpr_flops(br.jaxpr))
        yield best.jaxpr, 1
        return
    if eqn.primitive.name == "while":
        yield p["body_jaxpr"].jaxpr, 1      # trip count unknown: counted once
        return
    if eqn.primitive.name == "pallas_call":  # the kernel's body once per grid program
        yield p["jaxpr"], math.prod(p["grid_mapping"].grid)
        return
    for v in p.values():
        if isinstance(v, jcore.ClosedJaxpr):
            yield v.jaxpr, 1
        elif isinstance(v, jcore.Jaxpr):
            yield v, 1


def jaxpr_flops(jaxpr) -> float:
    total = 0.0
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        if name == "dot_general":
            total += _dot_flops(eqn)
        elif name == "conv_general_dilated":
            total += _conv_flops(eqn)
        else:
            for sub, mult in _subjaxprs(eqn):
                total += mult * jaxpr_flops(sub)
    return total


def count(fn: Callable, *args, **kwargs) -> float:
    """Matmul + convolution FLOPs of one call of ``fn(*args)`` (args may be abstract)."""
    return jaxpr_flops(jax.make_jaxpr(fn)(*args, **kwargs).jaxpr)

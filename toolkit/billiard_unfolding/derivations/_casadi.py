"""Evaluate a CasADi SX Function on SymPy expressions: the package's own rule, read symbolically.

The controller (4) lives in the package as a CasADi Function (the simulators call it and the
FMUs compile its generated C).  :func:`sympy_call` replays that Function's instruction list
with SymPy operands, so a derivation checks the very expression the simulator evaluates
instead of a copy typed again.

Examples
--------
>>> import casadi as ca
>>> x = ca.SX.sym("x", 2)
>>> f = ca.Function("f", [x], [x[0] * x[1] + 2 * x[0]], ["x"], ["y"])
>>> a, b = sp.symbols("a b")
>>> sympy_call(f, x=sp.Matrix([a, b]))["y"]
Matrix([[a*b + 2*a]])
"""

from __future__ import annotations

import casadi as ca
import sympy as sp

__all__ = ["sympy_call"]

_BINARY = {
    ca.OP_ADD: lambda a, b: a + b,
    ca.OP_SUB: lambda a, b: a - b,
    ca.OP_MUL: lambda a, b: a * b,
    ca.OP_DIV: lambda a, b: a / b,
    ca.OP_POW: lambda a, b: a**b,
    ca.OP_CONSTPOW: lambda a, b: a**b,
    ca.OP_ATAN2: sp.atan2,
    ca.OP_FMIN: sp.Min,
    ca.OP_FMAX: sp.Max,
    ca.OP_HYPOT: lambda a, b: sp.sqrt(a**2 + b**2),
    ca.OP_LE: lambda a, b: sp.Le(a, b),
    ca.OP_LT: lambda a, b: sp.Lt(a, b),
    ca.OP_EQ: lambda a, b: sp.Eq(a, b),
    ca.OP_NE: lambda a, b: sp.Ne(a, b),
    ca.OP_AND: sp.And,
    ca.OP_OR: sp.Or,
    ca.OP_IF_ELSE_ZERO: lambda c, x: sp.Piecewise((x, c), (0, True)),
}
_UNARY = {
    ca.OP_NEG: lambda a: -a,
    ca.OP_SQ: lambda a: a**2,
    ca.OP_TWICE: lambda a: 2 * a,
    ca.OP_INV: lambda a: 1 / a,
    ca.OP_SQRT: sp.sqrt,
    ca.OP_SIN: sp.sin,
    ca.OP_COS: sp.cos,
    ca.OP_TAN: sp.tan,
    ca.OP_ATAN: sp.atan,
    ca.OP_EXP: sp.exp,
    ca.OP_LOG: sp.log,
    ca.OP_FLOOR: sp.floor,
    ca.OP_CEIL: sp.ceiling,
    ca.OP_FABS: sp.Abs,
    ca.OP_SIGN: sp.sign,
    ca.OP_NOT: sp.Not,
    ca.OP_ASSIGN: lambda a: a,
}


def _cell(sparsity, nz: int) -> tuple[int, int]:
    rows, cols = sparsity.get_triplet()
    return rows[nz], cols[nz]


def sympy_call(fn: ca.Function, **inputs) -> dict[str, sp.Matrix]:
    """The outputs of the SX Function ``fn`` (by name) for SymPy inputs given by name.

    Each input is a SymPy Matrix (or scalar) of the input's shape; a missing input raises
    ``ValueError`` naming it, as does an operation the replay does not know.
    """
    names_in, names_out = fn.name_in(), fn.name_out()
    missing = [n for n in names_in if n not in inputs]
    extra = [n for n in inputs if n not in names_in]
    if missing or extra:
        raise ValueError(f"sympy_call({fn.name()}): inputs must be exactly {names_in}; "
                         f"missing {missing}, unknown {extra}")
    args = []
    for i, name in enumerate(names_in):
        m = sp.Matrix([inputs[name]]) if not isinstance(inputs[name], sp.MatrixBase) else inputs[name]
        shape = (fn.size1_in(i), fn.size2_in(i))
        if m.shape != shape:
            if m.shape == shape[::-1] and 1 in shape:
                m = m.T
            else:
                raise ValueError(f"sympy_call({fn.name()}): input {name} must have shape {shape}, got {m.shape}")
        args.append(m)
    outs = [sp.zeros(fn.size1_out(i), fn.size2_out(i)) for i in range(fn.n_out())]
    w: dict[int, object] = {}
    for k in range(fn.n_instructions()):
        op, ins, out = fn.instruction_id(k), fn.instruction_input(k), fn.instruction_output(k)
        if op == ca.OP_INPUT:
            w[out[0]] = args[ins[0]][_cell(fn.sparsity_in(ins[0]), ins[1])]
        elif op == ca.OP_OUTPUT:
            outs[out[0]][_cell(fn.sparsity_out(out[0]), out[1])] = w[ins[0]]
        elif op == ca.OP_CONST:
            w[out[0]] = sp.nsimplify(fn.instruction_constant(k), rational=True)
        elif op in _BINARY:
            w[out[0]] = _BINARY[op](w[ins[0]], w[ins[1]])
        elif op in _UNARY:
            w[out[0]] = _UNARY[op](w[ins[0]])
        else:
            raise ValueError(f"sympy_call({fn.name()}): CasADi operation {op} is not supported")
    return {name: outs[i] for i, name in enumerate(names_out)}

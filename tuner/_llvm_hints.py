"""Code-generation hints of the batch kernels, as bits of one compile-time constant.

A kernel factory takes ``hints`` (an int of the bits below) and passes it down to
its step functions as a literal (each callee calls ``numba.literally`` on it), so
every combination is its own compiled specialisation with its own disk-cache entry:
a process may hold several (the warm-up times them side by side) and a cache
compiled with one is never loaded for another. Which bits a kernel family is
compiled with on this CPU is :mod:`tuner._hints`' business; none of them changes a
number, only the machine code.

* :data:`WIDE_VECTORS`: vectorise the step loops with 512-bit registers
  (:func:`_prefer_wide_vectors`; no effect on a CPU without AVX-512).
* :data:`INLINE_STEPS`: inline the step functions into the kernel after they are
  vectorised (:func:`_inline_into_callers`).
* :data:`MASKED_STORES`: let LLVM make masked stores of the running extremes and
  indices (:func:`_running_max`, :func:`_running_min`, :func:`_index_if`): a select
  stored back where one of its values was loaded becomes a masked store of the
  other where the CPU has one. AVX-512's masks make that cheap; AVX2's
  ``vmaskmovpd`` store is microcoded on AMD's CPUs, where the kernels ran a third
  slower with it. Without the bit the same numbers come from ``llvm.maxnum``,
  ``llvm.minnum`` and plain arithmetic, which vectorise to ordinary stores.
"""

from llvmlite import ir
from numba.core import cgutils, types
from numba.core.errors import TypingError
from numba.extending import intrinsic

__all__ = ["ALL_HINTS", "HINT_NAMES", "INLINE_STEPS", "MASKED_STORES", "NO_HINTS",
           "WIDE_VECTORS", "_index_if", "_inline_into_callers", "_prefer_wide_vectors",
           "_running_max", "_running_min", "hint_bits",
           "hint_names"]

WIDE_VECTORS = 1
INLINE_STEPS = 2
MASKED_STORES = 4
NO_HINTS = 0
ALL_HINTS = WIDE_VECTORS | INLINE_STEPS | MASKED_STORES
#: The name of each bit, as the environment variable and the recorded choice spell it.
HINT_NAMES = {"wide": WIDE_VECTORS, "inline": INLINE_STEPS, "masked": MASKED_STORES}


def hint_names(hints):
    """The names of the bits set in ``hints``, in :data:`HINT_NAMES` order."""
    return [name for name, bit in HINT_NAMES.items() if hints & bit]


def hint_bits(names):
    """The int of a list of hint names (the inverse of :func:`hint_names`).

    Raises
    ------
    ValueError
        A name that is not in :data:`HINT_NAMES`.
    """
    bits = NO_HINTS
    for name in names:
        if name not in HINT_NAMES:
            raise ValueError(f"unknown kernel hint {name!r}; expected names from "
                             f"{', '.join(HINT_NAMES)}")
        bits |= HINT_NAMES[name]
    return bits


def _literal_hints(hints):
    if not isinstance(hints, types.IntegerLiteral):
        raise TypingError("kernel hints must be a compile-time constant (call "
                          "numba.literally on the argument that carries them)")
    return hints.literal_value


@intrinsic(prefer_literal=True)
def _prefer_wide_vectors(typingctx, hints):
    """With bit :data:`WIDE_VECTORS` of ``hints``: ask LLVM to vectorise the calling
    function with 512-bit registers.

    LLVM's tuning for AVX-512 CPUs prefers 256-bit vectors (the safe choice for
    code that mixes a little vector work with much scalar work). The step loop is
    nothing but independent lanes of arithmetic, where twice the lanes per
    instruction paid on the Intel machine the kernels were first tuned on. This sets
    the function attribute clang sets for ``-mprefer-vector-width=512``; without
    AVX-512 LLVM uses the widest registers the CPU has, the same machine code as
    without it. llvmlite accepts only enum attributes, so the string attribute is
    added to its attribute set directly.

    Call it in the function that holds the loop itself, not in a caller: numba
    optimises each function on its own, vectorising its loops, before LLVM
    inlines it into the caller, so a hint on the caller comes too late.
    """
    wide = _literal_hints(hints) & WIDE_VECTORS

    def codegen(context, builder, signature, args):
        if wide:
            set.add(builder.function.attributes, '"prefer-vector-width"="512"')
        return context.get_dummy_value()

    return types.none(hints), codegen


@intrinsic(prefer_literal=True)
def _inline_into_callers(typingctx, hints):
    """With bit :data:`INLINE_STEPS` of ``hints``: ask LLVM to inline the calling
    function into every caller (``alwaysinline``).

    numba compiles each function to machine code of its own and the caller calls
    it, unless LLVM's inliner judges it small enough. A step function called
    once per time step with constant arguments (its mode and the rows it
    reads) pays for that call, and for arguments it cannot fold, on every step.
    Inlined by LLVM after numba has optimised and vectorised it, it keeps its
    vector loop and the constants fold; numba's own ``inline="always"`` inlines
    before that, where the combined function compiled slowly and no longer
    vectorised.
    """
    inline = _literal_hints(hints) & INLINE_STEPS

    def codegen(context, builder, signature, args):
        if inline:
            builder.function.attributes.add("alwaysinline")
        return context.get_dummy_value()

    return types.none(hints), codegen


def _float_pair(old, new):
    return isinstance(old, types.Float) and old == new


def _call_intrinsic(builder, name, args):
    fnty = ir.FunctionType(args[0].type, [a.type for a in args])
    return builder.call(cgutils.get_or_insert_function(builder.module, fnty, name), args)


def _running_extreme(name, above, doc):
    """The typing of a running extreme: ``new`` replaces ``old`` where ``new above old``
    (Python's ``max`` for ``">"``, ``min`` for ``"<"``), else ``llvm.<name>``."""

    def typer(typingctx, old, new, hints):
        if not _float_pair(old, new):
            return None
        masked = _literal_hints(hints) & MASKED_STORES

        def codegen(context, builder, signature, args):
            a, b, _ = args
            if masked:
                return builder.select(builder.fcmp_ordered(above, b, a), b, a)
            return _call_intrinsic(builder, f"llvm.{name}.f{old.bitwidth}", [a, b])

        return old(old, new, hints), codegen

    typer.__name__ = f"_running_{name[:3]}"
    typer.__doc__ = doc
    return intrinsic(prefer_literal=True)(typer)


_running_max = _running_extreme("maxnum", ">", """``max(old, new)``, the new value of a
running maximum ``old`` (never NaN).

With :data:`MASKED_STORES`, Python's ``max``: a select, which LLVM makes a masked store
when it is stored back where ``old`` was loaded. Without, ``llvm.maxnum``: the same
number for an ``old`` that is not NaN (x86 computes it as ``new > old ? new : old``
after a NaN check of ``old``, signed zeros included), and no masked store.
""")
_running_min = _running_extreme("minnum", "<", """``min(old, new)`` for a running minimum
``old`` (never NaN); the forms as in :func:`_running_max` (``llvm.minnum`` without
:data:`MASKED_STORES`).
""")


@intrinsic(prefer_literal=True)
def _index_if(typingctx, cond, k, old, hints):
    """``k if cond else old`` for sample indices (whole numbers held as floats).

    With :data:`MASKED_STORES` a select (a masked store where it is stored back
    over ``old``); without, ``old + (k - old) * cond``, exact for whole numbers
    below 2**52, as plain arithmetic.
    """
    if not (isinstance(cond, types.Boolean) and _float_pair(k, old)):
        return None
    masked = _literal_hints(hints) & MASKED_STORES

    def codegen(context, builder, signature, args):
        c, kv, ov, _ = args
        if masked:
            return builder.select(c, kv, ov)
        flag = builder.uitofp(c, kv.type)
        return builder.fadd(ov, builder.fmul(builder.fsub(kv, ov), flag))

    return k(cond, k, old, hints), codegen

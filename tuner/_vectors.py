"""LLVM hints numba does not expose: vectorise with the widest registers, inline."""

from numba.core import types
from numba.extending import intrinsic

__all__ = ["_inline_into_callers", "_prefer_wide_vectors"]


@intrinsic
def _prefer_wide_vectors(typingctx):
    """Ask LLVM to vectorise the calling function with 512-bit registers.

    LLVM's tuning for AVX-512 CPUs prefers 256-bit vectors (the safe choice for
    code that mixes a little vector work with much scalar work). The step loop is
    nothing but independent lanes of arithmetic, where twice the lanes per
    instruction pays. This sets the function attribute clang sets for
    ``-mprefer-vector-width=512``; without AVX-512 LLVM uses the widest
    registers the CPU has, as before. llvmlite accepts only enum attributes, so
    the string attribute is added to its attribute set directly.

    Call it in the function that holds the loop itself, not in a caller: numba
    optimises each function on its own, vectorising its loops, before LLVM
    inlines it into the caller, so a hint on the caller comes too late.
    """
    def codegen(context, builder, signature, args):
        set.add(builder.function.attributes, '"prefer-vector-width"="512"')
        return context.get_dummy_value()

    return types.none(), codegen


@intrinsic
def _inline_into_callers(typingctx):
    """Ask LLVM to inline the calling function into every caller (``alwaysinline``).

    numba compiles each function to machine code of its own and the caller calls
    it, unless LLVM's inliner judges it small enough. A step function called
    once per time step with constant arguments (its mode and the rows it
    reads) pays for that call, and for arguments it cannot fold, on every step.
    Inlined by LLVM after numba has optimised and vectorised it, it keeps its
    vector loop and the constants fold; numba's own ``inline="always"`` inlines
    before that, where the combined function compiled slowly and no longer
    vectorised.
    """
    def codegen(context, builder, signature, args):
        builder.function.attributes.add("alwaysinline")
        return context.get_dummy_value()

    return types.none(), codegen

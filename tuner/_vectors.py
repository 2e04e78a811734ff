"""An LLVM hint numba does not expose: vectorise with the widest registers."""

from numba.core import types
from numba.extending import intrinsic

__all__ = ["_prefer_wide_vectors"]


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
    """
    def codegen(context, builder, signature, args):
        set.add(builder.function.attributes, '"prefer-vector-width"="512"')
        return context.get_dummy_value()

    return types.none(), codegen

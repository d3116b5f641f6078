"""Arrays the tick loop borrows for the length of one call, so numba counts no references.

numba counts references to every array it holds: passing an array to a compiled function,
binding it to a name, taking a view, each is an atomic increment and a later decrement of
the array's counter (``NRT_incref``/``NRT_decref``). The tick loop hands its state's
arrays to a dozen stages per joint, and those atomic counts took a quarter to two fifths of
its time (found with ``perf`` and ``gdb``). Every one of those arrays is owned by the
caller (the fuser's state, the prepared observations) and outlives the call, so nothing in
the loop needs to count them.

:func:`borrowed` gives a tuple of arrays (named tuples nested to any depth, None and scalars
left as they are) whose arrays have no memory-info pointer: numba's reference counting
skips an array without one (a null check, no atomic operation), as it does for an array
made by ``numba.carray``. The data, shapes and strides are the same arrays'. Arrays the loop
allocates itself are counted as usual.

The one rule: nothing borrowed may outlive the call that borrowed it (no borrowed array is
returned or stored in an object that is). ``fuse_ticks`` returns nothing and writes only
into the arrays it was given.
"""

from __future__ import annotations

from numba.core import cgutils, types
from numba.extending import intrinsic

__all__ = ["borrowed"]


def _borrow(context, builder, typ, value):
    """``value`` of numba type ``typ`` with every array inside it borrowed."""
    if isinstance(typ, types.Array):
        array = cgutils.create_struct_proxy(typ)(context, builder, value=value)
        array.meminfo = cgutils.get_null_value(array.meminfo.type)
        array.parent = cgutils.get_null_value(array.parent.type)
        return array._getvalue()
    if isinstance(typ, types.BaseTuple):  # tuples and named tuples, member by member
        out = value
        for i, member in enumerate(typ.types):
            item = builder.extract_value(value, i)
            out = builder.insert_value(out, _borrow(context, builder, member, item), i)
        return out
    # anything else is returned as a new reference, as numba expects of an intrinsic
    # (scalars and None hold none; a list or a dict would)
    if context.enable_nrt:
        context.nrt.incref(builder, typ, value)
    return value


@intrinsic
def borrowed(typingctx, value):
    """``value`` (an array, or a tuple or named tuple holding arrays) with its arrays
    borrowed: the same type, the same data, no reference counting."""
    def codegen(context, builder, signature, args):
        return _borrow(context, builder, signature.args[0], args[0])

    return value(value), codegen

"""Calling a numba kernel through its compiled entry point, for arguments of fixed types.

A call through a numba dispatcher first resolves the numba type of every argument (about
0.1 us per array, 0.5-1 us per record array such as the plant record or a sensor frame) to
pick the compiled overload, then unboxes the arguments and runs the machine code. In the
closed loop the same kernels are called 10^4 times per simulated second with arguments whose
types never change, so the resolution is the same work every time: :func:`bind_on_first_call`
makes it once. The first call goes through the dispatcher (compiling or loading the cache as
usual); later calls go straight to the overload that first call selected
(``Dispatcher.overloads[types].entry_point``, what ``Dispatcher.get_overload`` returns): the
same machine code on the same unboxed values, so the results are the dispatcher's bit for bit.

The promise the caller makes: every later call passes arguments of the types of the first
(same dtype, number of dimensions, layout, writeability; Python float/int/bool scalars in the
same places). An array of another layout would be read with the wrong indexing, so bind only
calls whose arguments are arrays the caller owns (fixed buffers and their views), never
arrays that arrive from outside (a decoded wire message).
"""
from __future__ import annotations


def entry_point(dispatcher, args: tuple):
    """The compiled entry of numba ``dispatcher`` for the types of ``args`` (a call with them
    must have been made, so that the overload exists); the dispatcher itself when numba has
    no overload under exactly those types (nothing is lost but the shortcut)."""
    try:
        sig = tuple(dispatcher.typeof_pyval(a) for a in args)
        return dispatcher.overloads[sig].entry_point
    except (AttributeError, KeyError):
        return dispatcher


def bind_on_first_call(owner, attribute: str, dispatcher):
    """A callable for ``owner.<attribute>``: its first call runs ``dispatcher(*args)`` and then
    sets ``owner.<attribute>`` to ``entry_point(dispatcher, args)``, so that the owner's later
    calls ``owner.<attribute>(...)`` skip the type resolution. Returns the first call's result."""

    def first_call(*args):
        result = dispatcher(*args)
        setattr(owner, attribute, entry_point(dispatcher, args))
        return result

    return first_call

# Types for the part of numba this project uses: the `njit` decorator. numba's own `njit(*args,
# **kws)` is unannotated, which would make every compiled kernel an untyped function. A kernel is
# called with the arguments of its Python definition and returns what that returns, so the
# decorator keeps the definition's signature; `py_func` and `signatures` are the dispatcher's
# attributes that the code and tests read. mypy finds this stub through `mypy_path`.

from collections.abc import Callable
from typing import Any, Generic, ParamSpec, TypeVar, overload

_P = ParamSpec("_P")
_R = TypeVar("_R")

class Dispatcher(Generic[_P, _R]):
    py_func: Callable[_P, _R]
    signatures: list[tuple[Any, ...]]
    def __call__(self, *args: _P.args, **kwargs: _P.kwargs) -> _R: ...

@overload
def njit(func: Callable[_P, _R], /) -> Dispatcher[_P, _R]: ...
@overload
def njit(
    signature: str | None = None, /, **options: Any
) -> Callable[[Callable[_P, _R]], Dispatcher[_P, _R]]: ...

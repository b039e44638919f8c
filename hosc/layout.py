"""Flat vectors laid out from one declaration of named blocks: the compiled code's state, settings and outputs.

A `Layout` is declared once as (name, size) pairs in order; every offset, slice and the total size come from it,
so that the compiled kernels (which read module-level integers as compile-time constants) and the Python that
packs and unpacks the same vectors cannot disagree.
"""


class Layout:
    """Named blocks of a flat vector, in the order declared."""

    def __init__(self, *blocks: tuple[str, int]):
        self._start, self._size = {}, {}
        offset = 0
        for name, size in blocks:
            if name in self._start:
                raise ValueError(f"block {name!r} is declared twice")
            if not (isinstance(size, int) and size >= 0):
                raise ValueError(f"block {name!r} has size {size!r}; allowed: an int >= 0")
            self._start[name], self._size[name] = offset, size
            offset += size
        self.size = offset

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._start)

    def start(self, name: str) -> int:
        return self._start[name]

    def slice(self, name: str) -> slice:
        return slice(self._start[name], self._start[name] + self._size[name])

    def block_size(self, name: str) -> int:
        return self._size[name]

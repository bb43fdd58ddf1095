"""The planners' one binary min-heap (numba): keys with node ids and, optionally, each
node's position in the heap for decrease-key (Dijkstra on the grid).

The heap is ``key[:size]`` / ``node[:size]``; ``pos[node]`` is the node's index in the
heap, ``-1`` never inserted, ``-2`` popped. Pass an empty ``pos`` to skip position
tracking (the visibility query heapifies its candidates and only pops).
"""

from __future__ import annotations

from mrpp_env._jit import njit


@njit
def sift_down(key, node, pos, i, size):  # pragma: no cover
    """Restore the heap property below position ``i`` of ``key[:size]``.

    The moving entry is held aside and written once at its final place (a "hole"
    sift): the same comparisons and the same final arrays as swapping at each level."""
    track = pos.shape[0] > 0
    k = key[i]
    item = node[i]
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        c = left
        if left + 1 < size and key[left + 1] < key[left]:
            c = left + 1
        if k <= key[c]:
            break
        key[i] = key[c]
        node[i] = node[c]
        if track:
            pos[node[i]] = i
        i = c
    key[i] = k
    node[i] = item
    if track:
        pos[item] = i


@njit
def _sift_up(key, node, pos, i):  # pragma: no cover
    """Move entry ``i`` up to its place (a hole sift, as :func:`sift_down`)."""
    track = pos.shape[0] > 0
    k = key[i]
    item = node[i]
    while i > 0:
        p = (i - 1) // 2
        if key[p] <= k:
            break
        key[i] = key[p]
        node[i] = node[p]
        if track:
            pos[node[i]] = i
        i = p
    key[i] = k
    node[i] = item
    if track:
        pos[item] = i


@njit
def heap_update(key, node, pos, size, item, value):  # pragma: no cover
    """Insert ``item`` with ``value`` or decrease its key; returns the new size."""
    i = pos[item]
    if i < 0:
        i = size
        size += 1
        node[i] = item
    key[i] = value
    _sift_up(key, node, pos, i)
    return size


@njit
def heap_pop(key, node, pos, size):  # pragma: no cover
    """Pop the minimum: ``(item, value, new_size)``; the item's position becomes -2."""
    item = node[0]
    value = key[0]
    pos[item] = -2
    size -= 1
    if size > 0:
        key[0] = key[size]
        node[0] = node[size]
        pos[node[0]] = 0
        sift_down(key, node, pos, 0, size)
    return item, value, size


@njit
def heap_push(key, node, size, item, value):  # pragma: no cover
    """Append ``item`` with ``value`` to a heap without position tracking (it must not be
    in the heap yet); returns the new size."""
    key[size] = value
    node[size] = item
    _sift_up(key, node, node[:0], size)
    return size + 1


@njit
def heap_drop(key, node, size):  # pragma: no cover
    """Remove the minimum of a heap without position tracking; returns the new size."""
    size -= 1
    if size > 0:
        key[0] = key[size]
        node[0] = node[size]
        sift_down(key, node, node[:0], 0, size)
    return size


@njit
def heap_build(key, node, size):  # pragma: no cover
    """Make ``key[:size]`` / ``node[:size]`` a heap without position tracking (bottom-up,
    O(size))."""
    no_pos = node[:0]  # (one empty view for all the sifts: a view per call costs)
    for i in range(size // 2 - 1, -1, -1):
        sift_down(key, node, no_pos, i, size)

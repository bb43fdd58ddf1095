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
    """Restore the heap property below position ``i`` of ``key[:size]``."""
    track = pos.shape[0] > 0
    while True:
        left = 2 * i + 1
        if left >= size:
            return
        c = left
        if left + 1 < size and key[left + 1] < key[left]:
            c = left + 1
        if key[i] <= key[c]:
            return
        key[c], key[i] = key[i], key[c]
        node[c], node[i] = node[i], node[c]
        if track:
            pos[node[c]] = c
            pos[node[i]] = i
        i = c


@njit
def heap_update(key, node, pos, size, item, value):  # pragma: no cover
    """Insert ``item`` with ``value`` or decrease its key; returns the new size."""
    i = pos[item]
    if i < 0:
        i = size
        size += 1
        node[i] = item
        pos[item] = i
    key[i] = value
    while i > 0:
        p = (i - 1) // 2
        if key[p] <= key[i]:
            break
        key[p], key[i] = key[i], key[p]
        node[p], node[i] = node[i], node[p]
        pos[node[p]] = p
        pos[node[i]] = i
        i = p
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

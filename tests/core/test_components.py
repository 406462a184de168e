"""Connected components (core.components): known layouts."""

import numpy as np
import pytest

from expressive_addon.core.components import component_stats, label


def test_diagonal_joins_in_8_not_in_4():
    m = np.zeros((6, 8), bool)
    m[0, 0] = m[1, 1] = True          # diagonal pair
    m[3, 3:6] = True                  # a bar
    m[5, 7] = True                    # a dot
    lab, n = label(m)
    assert n == 3
    assert lab[0, 0] == lab[1, 1] == 1 and set(lab[3, 3:6]) == {2} and lab[5, 7] == 3
    assert (lab[~m] == 0).all()
    assert label(m, connectivity=4)[1] == 4


def test_long_serpentine_is_one_component():
    s = np.zeros((200, 200), bool)
    s[::2] = True
    for i in range(1, 199, 2):
        s[i, 199 if (i // 2) % 2 == 0 else 0] = True
    lab, n = label(s)
    assert n == 1 and (lab[s] == 1).all()
    assert label(s.T[::-1].copy())[1] == 1


def test_stats_sizes_and_maxima():
    m = np.zeros((5, 5), bool)
    m[0, :3] = True
    m[4, 4] = True
    v = np.arange(25, dtype=float).reshape(5, 5)
    lab, n = label(m)
    sizes, mx = component_stats(lab, n, v)
    assert list(sizes[1:]) == [3, 1] and sizes[0] == 21
    assert mx[1] == 2 and mx[2] == 24


def test_bad_input():
    with pytest.raises(ValueError, match="shape"):
        label(np.zeros(4, bool))
    with pytest.raises(ValueError, match="connectivity"):
        label(np.zeros((2, 2), bool), connectivity=6)
    lab, n = label(np.zeros((3, 3), bool))
    assert n == 0 and not lab.any()

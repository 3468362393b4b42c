"""Table 8 action fields: flat index <-> fields is mixed radix with the first field most significant."""

from __future__ import annotations

import numpy as np
import pytest

from common.envs.maccsp import decode_action, encode_action, field_sizes, n_actions
from common.envs.maccsp.actions import decode_table


def test_paper_action_count() -> None:
    assert field_sizes(7) == (5, 3, 3, 4, 3, 7)
    assert n_actions(7) == 3780


def test_mixed_radix_order() -> None:
    assert encode_action([0, 0, 0, 0, 0, 1], 7) == 1
    assert encode_action([0, 0, 0, 0, 1, 0], 7) == 7
    assert encode_action([0, 0, 0, 1, 0, 0], 7) == 21
    assert encode_action([0, 0, 1, 0, 0, 0], 7) == 84
    assert encode_action([0, 1, 0, 0, 0, 0], 7) == 252
    assert encode_action([1, 0, 0, 0, 0, 0], 7) == 756
    assert encode_action([4, 2, 2, 3, 2, 6], 7) == 3779
    assert decode_action(756 + 252 + 6, 7).tolist() == [1, 1, 0, 0, 0, 6]


def test_round_trip_every_index() -> None:
    for m in (1, 4, 7):
        flat = np.arange(n_actions(m))
        fields = decode_action(flat, m)
        assert fields.shape == (n_actions(m), 6)
        np.testing.assert_array_equal(encode_action(fields, m), flat)
    assert not decode_table(7).flags.writeable


def test_out_of_range_is_refused() -> None:
    with pytest.raises(ValueError):
        encode_action([5, 0, 0, 0, 0, 0], 7)
    with pytest.raises(ValueError):
        encode_action([0, 0, 0, 0, 0, 7], 7)
    with pytest.raises(ValueError):
        decode_action(3780, 7)
    with pytest.raises(ValueError):
        decode_action(-1, 7)

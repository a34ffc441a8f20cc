"""Jet bookkeeping: set partitions, Faà di Bruno and Leibniz terms, input jets."""

import torch

from autoint_cli.engine.jet import Jet, _set_partitions, faa_di_bruno_terms, leibniz_terms


def test_set_partitions_are_bell_numbers():
    # Bell numbers 1, 1, 2, 5, 15 for sets of 0..4 elements
    assert [len(list(_set_partitions((1 << n) - 1))) for n in range(5)] == [1, 1, 2, 5, 15]
    for p in _set_partitions(0b111):
        union = 0
        for block in p:
            assert block and not union & block
            union |= block
        assert union == 0b111


def test_faa_di_bruno_three_coordinates():
    terms = dict(faa_di_bruno_terms((0, 1, 2, 4)))  # input linear in x: no mixed input streams
    assert sorted(terms) == list(range(8))
    # f(z)_{123} = f'''(z) z1 z2 z4 only (z12 etc. are zero)
    assert terms[7] == ((3, (1, 2, 4)),)
    full = dict(faa_di_bruno_terms(tuple(range(8))))
    assert sorted(k for k, _ in full[7]) == [1, 2, 2, 2, 3]  # 5 partitions of a 3-set


def test_leibniz_terms():
    terms = dict(leibniz_terms((0, 1), (0, 2)))
    assert terms[3] == ((1, 2),)  # (ab)_12 = a_1 b_2 when a_12, a_2, b_1, b_12 are zero
    assert terms[0] == ((0, 0),)


def test_input_jet_streams_are_unit_vectors():
    x = torch.rand(4, 3)
    j = Jet.from_input(x, (2, 0))
    assert j.masks == (0, 1, 2)
    assert torch.equal(j.stream(1), torch.tensor([0.0, 0, 1]).expand(4, 3))
    assert torch.equal(j.stream(2), torch.tensor([1.0, 0, 0]).expand(4, 3))
    assert j.stream(3) is None
    assert torch.equal(j.with_masks((0, 1, 2, 3)).stream(3), torch.zeros(4, 3))

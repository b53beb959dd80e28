import numpy as np
import pytest

from sli.runtime.interaction import SLI_REACH, fd_beep, fdv_beep, parse_interaction


def test_fd_beeps_only_inside_distance():
    assert fd_beep(np.array([[0.9, 0.0], [3.0, 1.0]]), 1.0)
    assert not fd_beep(np.array([[1.1, 0.0], [3.0, 1.0]]), 1.0)
    assert not fd_beep(np.zeros((0, 2)), 1.0)


def test_fdv_needs_near_fast_and_towards():
    rel = np.array([[0.8, 0.0]])
    towards = np.array([[-0.6, 0.0]])
    assert fdv_beep(rel, towards, 1.0, 0.5)
    assert not fdv_beep(rel, -towards, 1.0, 0.5)  # walking away
    assert not fdv_beep(rel, towards * 0.5, 1.0, 0.5)  # too slow
    assert not fdv_beep(rel * 2, towards, 1.0, 0.5)  # too far
    # "there is a pedestrian": one qualifying pedestrian among others is enough
    assert fdv_beep(
        np.array([[5.0, 5.0], [0.8, 0.0]]), np.array([[0.0, 0.0], [-0.6, 0.0]]), 1.0, 0.5
    )


@pytest.mark.parametrize(
    "text,label",
    [
        ("none", "Base"),
        ("sli", "SLI"),
        ("sli:1.0", "SLI(reach 1)"),
        ("sli:1.5", "SLI(reach 1.5)"),
        ("fd:1.0", "FD(1)"),
        ("fdv:1.0,0.3", "FDV(1, 0.3)"),
    ],
)
def test_parse_valid(text, label):
    assert parse_interaction(text).label() == label


def test_plain_sli_is_the_model_alone_and_sli_d_adds_a_reach():
    sli = parse_interaction("sli")
    assert sli.distance == SLI_REACH
    assert sli.sli_may_beep(np.array([[3.0, 0.0]]))
    assert sli.sli_may_beep(np.zeros((0, 2)))
    gated = parse_interaction("sli:1.0")
    assert gated.sli_may_beep(np.array([[3.0, 0.0], [0.6, -0.7]]))  # 0.92 m away
    assert not gated.sli_may_beep(np.array([[0.8, 0.7]]))  # 1.06 m away
    assert not gated.sli_may_beep(np.zeros((0, 2)))


@pytest.mark.parametrize(
    "text", ["fd", "fd:x", "fdv:1.0", "fd:-1", "fd:nan", "sli:-1", "sli:1,2", "none:1", "beep"]
)
def test_parse_invalid(text):
    with pytest.raises(ValueError):
        parse_interaction(text)

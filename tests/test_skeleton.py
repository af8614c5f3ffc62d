"""Unit tests of jcmm_viz.skeleton.Skeleton: top-down order, tree queries, validation."""

from __future__ import annotations

import numpy as np
import pytest

from jcmm_viz.skeleton import MIN_BONE_MM, Skeleton


def assert_top_down(skeleton: Skeleton) -> None:
    """Every joint appears exactly once, after its parent."""
    order = skeleton.order
    assert sorted(order) == list(range(len(skeleton.joints)))
    position = {j: k for k, j in enumerate(order)}
    for j, p in enumerate(skeleton.parents):
        if p != -1:
            assert position[p] < position[j], (skeleton.joints[p], skeleton.joints[j])


def test_chain_in_listed_order() -> None:
    sk = Skeleton.from_names(
        ["right_shoulder", "right_elbow", "right_wrist"], [None, "right_shoulder", "right_elbow"]
    )
    assert sk.parents == (-1, 0, 1)
    assert sk.order == (0, 1, 2)
    assert sk.roots == (0,)
    assert sk.bones == ((0, 1), (1, 2))
    assert sk.children(0) == (1,) and sk.children(1) == (2,) and sk.children(2) == ()
    assert sk.index("right_wrist") == 2


def test_chain_listed_bottom_up_is_ordered_top_down() -> None:
    sk = Skeleton.from_names(["wrist", "elbow", "shoulder"], ["elbow", "shoulder", None])
    assert sk.parents == (1, 2, -1)
    assert sk.order == (2, 1, 0)
    assert sk.roots == (2,)
    assert sk.bones == ((2, 1), (1, 0))
    assert_top_down(sk)


TWO_ARMS = ["left_elbow", "shoulder_centre", "right_shoulder", "right_elbow", "left_shoulder"]
TWO_ARM_PARENTS = ["left_shoulder", None, "shoulder_centre", "right_shoulder", "shoulder_centre"]


def test_two_arm_tree() -> None:
    sk = Skeleton.from_names(TWO_ARMS, TWO_ARM_PARENTS)
    assert sk.parents == (4, -1, 1, 2, 1)
    assert_top_down(sk)
    # Depth first, then index: centre; both shoulders; both elbows.
    assert sk.order == (1, 2, 4, 0, 3)
    assert sk.roots == (1,)
    assert sk.bones == ((1, 2), (1, 4), (4, 0), (2, 3))
    assert sk.children(1) == (2, 4)
    assert sk.children(4) == (0,)
    assert sk.children(2) == (3,)
    assert sk.children(0) == () and sk.children(3) == ()


def test_forest_has_several_roots() -> None:
    sk = Skeleton.from_names(["a", "b", "c", "d"], [None, "a", None, "c"])
    assert sk.roots == (0, 2)
    assert sk.order == (0, 2, 1, 3)
    assert sk.bones == ((0, 1), (2, 3))


def test_bone_lengths() -> None:
    sk = Skeleton.from_names(TWO_ARMS, TWO_ARM_PARENTS)
    positions = np.array(
        [
            [-400.0, 0.0, 1100.0],  # left_elbow
            [0.0, 0.0, 1400.0],  # shoulder_centre
            [200.0, 0.0, 1400.0],  # right_shoulder
            [200.0, 300.0, 1000.0],  # right_elbow
            [-200.0, 0.0, 1400.0],  # left_shoulder
        ]
    )
    lengths = sk.bone_lengths(positions)
    assert np.isnan(lengths[1])
    np.testing.assert_allclose(
        lengths[[0, 2, 3, 4]], [np.hypot(200, 300), 200, 500, 200], rtol=1e-12
    )


def test_single_joint() -> None:
    sk = Skeleton.from_names(["root"], [None])
    assert sk.order == (0,) and sk.roots == (0,) and sk.bones == ()
    assert np.isnan(sk.bone_lengths(np.zeros((1, 3)))).all()


def test_unknown_parent_names_both_joints() -> None:
    with pytest.raises(ValueError, match=r"^parents\[1\] \(elbow\) names unknown parent 'shouldr'"):
        Skeleton.from_names(["shoulder", "elbow"], [None, "shouldr"])


def test_unknown_parent_suggests_a_close_name() -> None:
    with pytest.raises(ValueError, match=r"not one of joints \(did you mean 'shoulder'\?\)$"):
        Skeleton.from_names(["shoulder", "elbow"], [None, "shouldr"])
    with pytest.raises(ValueError, match=r"not one of joints$"):
        Skeleton.from_names(["shoulder", "elbow"], [None, "pelvis"])


def test_self_parent_names_the_joint() -> None:
    with pytest.raises(ValueError, match=r"^parents\[1\] \(elbow\) is its own parent$"):
        Skeleton.from_names(["shoulder", "elbow"], [None, "elbow"])


def test_two_cycle_names_the_joints() -> None:
    with pytest.raises(ValueError, match=r"cycle: a -> b -> a \(every chain"):
        Skeleton.from_names(["root", "a", "b"], [None, "b", "a"])


def test_cycle_below_a_tail_names_only_the_cycle() -> None:
    with pytest.raises(ValueError, match=r"cycle: (b -> c -> b|c -> b -> c) \("):
        Skeleton.from_names(["root", "a", "b", "c"], [None, "b", "c", "b"])


def test_no_root_is_refused_before_looking_for_cycles() -> None:
    with pytest.raises(ValueError, match=r"^parents has no root"):
        Skeleton.from_names(["a", "b"], ["b", "a"])
    with pytest.raises(ValueError, match=r"^parents has no root"):
        Skeleton(("a", "b"), (1, 0))


def test_length_mismatch() -> None:
    # The message gives the two counts (it does not list joint names).
    with pytest.raises(ValueError, match=r"^parents has 2 entries but joints has 3;"):
        Skeleton.from_names(["a", "b", "c"], [None, "a"])
    with pytest.raises(ValueError, match=r"^parents has 2 entries but joints has 1;"):
        Skeleton.from_names(["a"], [None, "a"])
    with pytest.raises(ValueError, match=r"^parents has 1 entries but joints has 2;"):
        Skeleton(("a", "b"), (-1,))


@pytest.mark.parametrize(
    ("joints", "message"),
    [
        ([], r"^joints is empty"),
        (["a", "a"], r"^joints\[1\] 'a' repeats joints\[0\]; joint names must be unique$"),
        (["a", ""], r"^joints\[1\] must be a non-empty string \(a joint name\), got ''$"),
        (["a", "  "], r"^joints\[1\] must be a non-empty string"),
        (["a", 7], r"^joints\[1\] must be a non-empty string \(a joint name\), got 7$"),
        ([None], r"^joints\[0\] must be a non-empty string"),
    ],
)
def test_bad_joint_names_are_refused_by_both_constructors(joints, message) -> None:
    with pytest.raises(ValueError, match=message):
        Skeleton.from_names(joints, [None] * len(joints))
    with pytest.raises(ValueError, match=message):
        Skeleton(tuple(joints), (-1,) * len(joints))


def test_parent_that_is_not_a_name_is_refused() -> None:
    with pytest.raises(ValueError, match=r"^parents\[1\] \(b\) must be a joint name, .* got 0$"):
        Skeleton.from_names(["a", "b"], [None, 0])


@pytest.mark.parametrize("parent", [5, -2, 1.0, "0", True])
def test_direct_constructor_rejects_bad_parent_indices(parent) -> None:
    with pytest.raises(ValueError, match=r"^parents\[0\] \(a\) has an invalid parent"):
        Skeleton(("a", "b"), (parent, -1))


def test_direct_constructor_rejects_a_self_parent() -> None:
    with pytest.raises(ValueError, match=r"^parents\[1\] \(b\) is its own parent$"):
        Skeleton(("a", "b"), (-1, 1))


def test_check_bones_refuses_a_degenerate_bone() -> None:
    sk = Skeleton.from_names(["shoulder", "elbow", "wrist"], [None, "shoulder", "elbow"])
    good = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 300.0], [0.0, 250.0, 300.0]])
    np.testing.assert_array_equal(sk.check_bones(good), sk.bone_lengths(good))
    short = good.copy()
    short[2] = short[1] + [0.0, 0.0, 0.5 * MIN_BONE_MM]
    with pytest.raises(ValueError, match=r"^bone elbow -> wrist is 0.5 mm long; .* at least 1 mm"):
        sk.check_bones(short)
    at_limit = good.copy()
    at_limit[2] = at_limit[1] + [MIN_BONE_MM, 0.0, 0.0]
    sk.check_bones(at_limit)  # exactly MIN_BONE_MM is long enough
    both = good.copy()
    both[1] = both[0]
    both[2] = both[0]
    with pytest.raises(ValueError, match=r"^bone shoulder -> elbow is 0 mm"):  # top down
        sk.check_bones(both)
    unknown = good.copy()
    unknown[2] = np.nan
    sk.check_bones(unknown)  # an unknown end is not a degenerate bone

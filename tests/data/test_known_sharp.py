"""Which training images the data declares all-in-focus (dofnerf.data.layout.known_sharp), and the lens
search's use of it (dofnerf.train.lens_search.declared_sharp: only groups of such images alone)."""

from types import SimpleNamespace

from dofnerf.data.layout import known_sharp
from dofnerf.train.lens_search import declared_sharp


def test_triplet_declares_its_f11_captures_only():
    kinds = ["f11", "f4_obj", "f4_bak", "f11"]
    assert known_sharp(kinds, "triplet", {"sharp": True, "source": "f11"}) == [True, False, False, True]


def test_llff_photos_are_declared_sharp_only_by_photos_sharp():
    kinds = ["f11"] * 3  # the llff label, whatever the photos' depth of field
    assert known_sharp(kinds, "llff", {"sharp": True, "source": "photos"}) == [True] * 3
    assert known_sharp(kinds, "llff", {"sharp": False, "source": "photos"}) == [False] * 3
    # sharp references elsewhere (an aif folder, every k-th image) say nothing of the training photos
    assert known_sharp(kinds, "llff", {"sharp": True, "source": "aif_folder"}) == [False] * 3
    assert known_sharp(kinds, "llff", {"sharp": True, "source": "every 8-th image"}) == [False] * 3


def _scene(kinds, layout="triplet"):
    return SimpleNamespace(kinds=kinds, extras={"layout": layout, "reference": {"sharp": True, "source": "f11"}})


def test_a_group_mixing_declared_sharp_and_other_images_is_searched():
    scene = _scene(["f11", "f4_obj", "f11", "f4_bak"])
    # per image groups, or f11 in its own aperture group: the f11 images start in focus
    assert declared_sharp(scene, {0: 0, 1: 1, 2: 2, 3: 3}) == [0, 2]
    assert declared_sharp(scene, {0: 1, 1: 0, 2: 1, 3: 0}) == [0, 2]
    # one group for all (lens.groups=all): its K is shared, so the whole group is searched
    assert declared_sharp(scene, {0: 0, 1: 0, 2: 0, 3: 0}) == []

import pytest

from meshret.errors import JointMappingError, MeshretError
from meshret.joint_map import map_joints, normalize_name
from meshret.skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS

CMU = ("Hips LHipJoint LeftUpLeg LeftLeg LeftFoot LeftToeBase RHipJoint RightUpLeg RightLeg RightFoot RightToeBase "
       "LowerBack Spine Spine1 Neck Neck1 Head LeftShoulder LeftArm LeftForeArm LeftHand LeftFingerBase "
       "LeftHandIndex1 LThumb RightShoulder RightArm RightForeArm RightHand RightFingerBase RightHandIndex1 RThumb").split()
CMU_PARENTS = [-1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9, 0, 11, 12, 13, 14, 15, 13, 17, 18, 19, 20, 21, 20, 13, 24, 25, 26,
               27, 28, 27]


def test_normalize_strips_prefixes():
    assert normalize_name("mixamorig:LeftArm") == "leftarm"
    assert normalize_name("mixamorig12:LeftArm") == "leftarm"
    assert normalize_name("mixamorig_Left_Arm") == "leftarm"


def test_mixamo_prefixed_maps_identity():
    names = [f"mixamorig:{n}" for n in CANONICAL_JOINTS]
    jm = map_joints(names, CANONICAL_PARENTS)
    assert jm.scheme == "mixamo"
    assert jm.source == list(range(22))


def test_cmu_scheme():
    jm = map_joints(CMU, CMU_PARENTS)
    assert jm.scheme == "cmu"
    d = dict(jm.describe())
    assert d["Spine"] == "LowerBack" and d["Spine1"] == "Spine" and d["Spine2"] == "Spine1"
    assert d["Neck"] == "Neck" and d["Head"] == "Head"
    # Neck1 folds into Neck, finger joints into the hands, LHipJoint into the hips
    assert jm.fold[CMU.index("Neck1")] == CANONICAL_JOINTS.index("Neck")
    assert jm.fold[CMU.index("LThumb")] == CANONICAL_JOINTS.index("LeftHand")
    assert jm.fold[CMU.index("LHipJoint")] == 0


def test_bandai_scheme_has_virtual_spine1():
    names = ("joint_Root Hips Spine Chest Neck Head Shoulder_L UpperArm_L LowerArm_L Hand_L Shoulder_R UpperArm_R "
             "LowerArm_R Hand_R UpperLeg_L LowerLeg_L Foot_L Toes_L UpperLeg_R LowerLeg_R Foot_R Toes_R").split()
    parents = [-1, 0, 1, 2, 3, 4, 3, 6, 7, 8, 3, 10, 11, 12, 1, 14, 15, 16, 1, 18, 19, 20]
    jm = map_joints(names, parents)
    assert jm.scheme == "bandai"
    d = dict(jm.describe())
    assert d["Spine1"].startswith("<synthesised") and d["Spine2"] == "Chest" and d["LeftArm"] == "UpperArm_L"
    assert jm.fold[0] == 0  # joint_Root above the hips folds into the hips


def test_daz_scheme():
    names = "hip abdomen chest neck head lCollar lShldr lForeArm lHand rCollar rShldr rForeArm rHand lThigh lShin lFoot lToe rThigh rShin rFoot rToe".split()
    parents = [-1, 0, 1, 2, 3, 2, 5, 6, 7, 2, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19]
    jm = map_joints(names, parents)
    assert jm.scheme == "daz"
    d = dict(jm.describe())
    assert d["LeftArm"] == "lShldr" and d["LeftUpLeg"] == "lThigh" and d["LeftLeg"] == "lShin"


def test_unmappable_lists_missing_and_found():
    with pytest.raises(JointMappingError) as err:
        map_joints(["root", "a", "b"], [-1, 0, 1], where="toy.bvh")
    msg = str(err.value)
    assert "toy.bvh" in msg and "LeftHand" in msg and "root" in msg
    assert isinstance(err.value, MeshretError)


def test_user_mapping_file(tmp_path):
    names = [f"J{i}" for i in range(22)]
    mapping = "\n".join(f"{c}: J{i}" for i, c in enumerate(CANONICAL_JOINTS))
    f = tmp_path / "map.yaml"
    f.write_text(mapping)
    jm = map_joints(names, CANONICAL_PARENTS, f)
    assert jm.scheme == "user" and jm.source == list(range(22))


def test_hierarchy_mismatch_is_an_error():
    names = list(CANONICAL_JOINTS)
    parents = list(CANONICAL_PARENTS)
    parents[CANONICAL_JOINTS.index("LeftHand")] = 0  # hand hangs from the hips
    with pytest.raises(JointMappingError, match="not below"):
        map_joints(names, parents)

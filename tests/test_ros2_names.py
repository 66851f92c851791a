"""ROS 2 naming on the wire (rt/ topics, dds_ types), the gazesel id -> ROS name rule, domain
ids, QoS profiles and the loopback configuration. Pure Python: no DDS is opened here."""

from __future__ import annotations

import re

import pytest
from hypothesis import given
from hypothesis import strategies as st

from gazesel.ros2 import DEFAULT, LATCHED, SENSOR_DATA, QosProfile, dds_topic, dds_type, from_ros_id, join_topic, ros_id
from gazesel.ros2.dds import domain_id, loopback_config
from gazesel.ros2.names import check_topic, ros_type_of_dds

# ROS 2's rules for a name token (rcl's topic-name validation): alphanumerics and '_', not
# starting with a digit, no repeated '_'; gazesel's names also never end with '_'.
ROS_TOKEN = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


def test_topics_and_types_follow_ros2s_dds_mapping():
    assert dds_topic("/cmd_vel") == "rt/cmd_vel"
    assert dds_topic("/robot_0/humans/faces/tracked") == "rt/robot_0/humans/faces/tracked"
    assert dds_type("geometry_msgs/msg/Twist") == "geometry_msgs::msg::dds_::Twist_"
    assert dds_type("hri_msgs/msg/IdsMatch") == "hri_msgs::msg::dds_::IdsMatch_"
    assert ros_type_of_dds("std_msgs::msg::dds_::String_") == "std_msgs/msg/String"
    assert join_topic("/", "humans", "faces", "tracked") == "/humans/faces/tracked"
    assert join_topic("/r1", "gazesel", "assignment") == "/r1/gazesel/assignment"


@pytest.mark.parametrize("bad", ["cmd_vel", "/", "//a", "/a/", "/a//b", "/1a", "/a/2b", "/a__b", "/a-b", "/a.b",
                                 "", None, 3])
def test_bad_topic_names_are_refused_naming_the_argument(bad):
    with pytest.raises(ValueError, match="^odom: expected an absolute ROS 2 topic name"):
        check_topic(bad, "odom")


@pytest.mark.parametrize("bad", ["geometry_msgs/Twist", "geometry_msgs/msg/twist", "a/msg/", "Twist"])
def test_bad_type_names_are_refused(bad):
    with pytest.raises(ValueError, match="ros_type: expected pkg/msg/Name"):
        dds_type(bad)


@pytest.mark.parametrize("gid, token", [
    ("robot_0", "robot_0"), ("obama", "obama"), ("r1", "r1"), ("Alice", "Alice"),
    ("robot-1", "xrobot_2d1"), ("0", "x0"), ("7robot", "x7robot"), ("lab.a", "xlab_2ea"), (".", "x_2e"),
    ("xavier", "xxavier"), ("a__b", "xa_5f_5fb"), ("a_", "xa_5f"), ("_a", "x_5fa"), ("é", "x_c3_a9"),
])
def test_the_id_rule_on_examples(gid, token):
    assert ros_id(gid) == token
    assert from_ros_id(token) == gid


_GAZESEL_IDS = st.text(alphabet="abxXYZ019_.-", min_size=1, max_size=12)


@given(_GAZESEL_IDS)
def test_every_gazesel_id_maps_to_a_valid_ros_token_and_back(gid):
    token = ros_id(gid)
    assert ROS_TOKEN.match(token) and "__" not in token and not token.endswith("_"), token
    check_topic("/" + token)  # valid as a topic token too
    assert from_ros_id(token) == gid


@given(_GAZESEL_IDS, _GAZESEL_IDS)
def test_the_id_rule_is_injective(a, b):
    if a != b:
        assert ros_id(a) != ros_id(b)


@pytest.mark.parametrize("bad", ["", None, 5])
def test_ros_id_refuses_non_ids(bad):
    with pytest.raises(ValueError, match="^robot: expected a non-empty string"):
        ros_id(bad, "robot")


@pytest.mark.parametrize("token", ["x", "xrobot_30", "xa_zz", "a__b", "1a", "xa_5", "x_", "xab"])
def test_from_ros_id_refuses_tokens_the_rule_never_makes(token):
    with pytest.raises(ValueError, match="token:"):
        from_ros_id(token)


def test_domain_id_comes_from_the_override_then_ros_domain_id_then_zero():
    assert domain_id(None, {}) == 0
    assert domain_id(None, {"ROS_DOMAIN_ID": " 42 "}) == 42
    assert domain_id(7, {"ROS_DOMAIN_ID": "42"}) == 7
    assert domain_id(None, {"ROS_DOMAIN_ID": ""}) == 0
    with pytest.raises(ValueError, match=r"^ROS_DOMAIN_ID: expected an integer domain id in \[0, 232\], got 'x'"):
        domain_id(None, {"ROS_DOMAIN_ID": "x"})
    with pytest.raises(ValueError, match=r"^ROS_DOMAIN_ID: .*got 233"):
        domain_id(None, {"ROS_DOMAIN_ID": "233"})
    for bad in (-1, 1.5, True, "a"):
        with pytest.raises(ValueError, match="^ros_domain: expected an integer domain id"):
            domain_id(bad, {})


def test_qos_profiles_are_ros2s():
    assert QosProfile("reliable", "volatile", 10) == DEFAULT
    assert QosProfile("best_effort", "volatile", 5) == SENSOR_DATA
    assert QosProfile("reliable", "transient_local", 1) == LATCHED
    with pytest.raises(ValueError, match="reliability"):
        QosProfile("sometimes")
    with pytest.raises(ValueError, match="depth"):
        QosProfile(depth=0)


def test_the_loopback_configuration_keeps_dds_on_lo_without_multicast():
    xml = loopback_config(["localhost"])
    assert '<NetworkInterface name="lo"/>' in xml
    assert "<AllowMulticast>false</AllowMulticast>" in xml
    assert '<Peer address="localhost"/>' in xml

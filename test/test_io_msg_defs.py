"""Schema text, type hashes, QoS and metadata layout of the MCAP I/O layer, against independent tools."""

import subprocess
import sys
import textwrap

import pytest
import yaml
from ament_index_python.packages import get_package_share_directory
from conftest import ROOT
from mcap_ros2._dynamic import generate_dynamic
from rclpy.serialization import serialize_message
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from drone_density_ros.io import qos as qos_mod
from drone_density_ros.io.bag_metadata import TopicRecord, bag_metadata, metadata_file_text
from drone_density_ros.io.errors import MessageDefinitionError
from drone_density_ros.io.msg_defs import SEPARATOR, msg_dependencies, schema_text, split_type_name, type_hash
from drone_density_ros.io.rosbag2_yaml import dump

TYPES = ['nav_msgs/msg/Odometry', 'geometry_msgs/msg/AccelStamped', 'tf2_msgs/msg/TFMessage',
         'visualization_msgs/msg/MarkerArray', 'diagnostic_msgs/msg/DiagnosticArray', 'rosgraph_msgs/msg/Clock',
         'std_msgs/msg/Float64']


def msg_text(pkg, name):
    with open(f'{get_package_share_directory(pkg)}/msg/{name}.msg', encoding='utf-8') as f:
        return f.read()


def test_accel_stamped_schema_is_rosbag2s_concatenation():
    # rosbag2: own text, then per dependency "\n" + 80 '=' + "\nMSG: pkg/Type\n" + text, depth first,
    # the dependencies of one definition in std::set (sorted) order.
    def part(pkg, name):
        return f'\n{SEPARATOR}\nMSG: {pkg}/{name}\n' + msg_text(pkg, name)
    expected = (msg_text('geometry_msgs', 'AccelStamped') + part('geometry_msgs', 'Accel') + part('geometry_msgs', 'Vector3')
                + part('std_msgs', 'Header') + part('builtin_interfaces', 'Time'))
    assert schema_text('geometry_msgs/msg/AccelStamped') == expected
    assert len(SEPARATOR) == 80 and set(SEPARATOR) == {'='}


@pytest.mark.parametrize('type_name', TYPES)
def test_each_dependency_appears_once_and_completes_the_schema(type_name):
    text = schema_text(type_name)
    names = [line[5:] for line in text.splitlines() if line.startswith('MSG: ')]
    assert len(names) == len(set(names))
    assert all('/msg/' not in n for n in names)
    # rosbags parses the whole concatenation and, from it alone, computes the type hash the
    # rosidl generators installed: the schema holds every definition, complete and unaltered.
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, type_name))
    assert store.hash_rihs01(type_name) == type_hash(type_name)
    assert type_hash(type_name) == get_typestore(Stores.ROS2_JAZZY).hash_rihs01(type_name)


def test_mcap_ros2_decodes_rclpy_cdr_with_our_schema():
    from geometry_msgs.msg import AccelStamped
    msg = AccelStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id = 12, 345, 'world'
    msg.accel.linear.x, msg.accel.angular.z = 1.25, -3.5
    decode = generate_dynamic('geometry_msgs/msg/AccelStamped', schema_text('geometry_msgs/msg/AccelStamped'))
    out = decode['geometry_msgs/msg/AccelStamped'](serialize_message(msg))
    assert (out.header.stamp.sec, out.header.stamp.nanosec, out.header.frame_id) == (12, 345, 'world')
    assert (out.accel.linear.x, out.accel.angular.z) == (1.25, -3.5)


def test_dependency_parsing_handles_comments_constants_arrays_and_bounds():
    text = textwrap.dedent('''\
        # A comment mentioning geometry_msgs/Pose pose
        uint8 MODE_A=1  # constant, not a dependency
        string FOO="a # b"
        float64[36] covariance
        int32[] values
        string<=10 short_name
        string<=5[<=3] names
        wstring wide
        Vector3[<=4] vectors   # bare type: this package
          std_msgs/Header header
        builtin_interfaces/Time[2] stamps

        Point point
        ''')
    assert msg_dependencies(text, 'geometry_msgs') == [
        'builtin_interfaces/Time', 'geometry_msgs/Point', 'geometry_msgs/Vector3', 'std_msgs/Header']


def test_type_names_and_missing_definitions_are_clear_errors():
    assert split_type_name('nav_msgs/msg/Odometry') == ('nav_msgs', 'msg', 'Odometry')
    assert split_type_name('std_msgs/Header') == ('std_msgs', 'msg', 'Header')
    with pytest.raises(MessageDefinitionError, match='not a ROS message type name'):
        schema_text('Odometry')
    with pytest.raises(MessageDefinitionError, match="package 'no_such_msgs' is not in the ament index"):
        schema_text('no_such_msgs/msg/Thing')
    with pytest.raises(MessageDefinitionError, match='NoSuchType.json'):
        type_hash('std_msgs/msg/NoSuchType')


def test_msg_defs_work_without_ament_index_python_and_without_rclpy():
    # The fallback reads the ament index marker files on AMENT_PREFIX_PATH directly.
    code = textwrap.dedent('''\
        import sys
        sys.modules['ament_index_python'] = None
        sys.modules['ament_index_python.packages'] = None
        from drone_density_ros.io import msg_defs
        assert msg_defs.type_hash('nav_msgs/msg/Odometry').startswith('RIHS01_')
        assert 'MSG: std_msgs/Header' in msg_defs.schema_text('nav_msgs/msg/Odometry')
        import drone_density_ros.io, drone_density_ros.io.bag_reader, drone_density_ros.io.bag_writer
        bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py')]
        assert not bad, bad
        ''')
    out = subprocess.run([sys.executable, '-c', code], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_qos_profiles_in_rosbag2_version_9_form():
    import rclpy.qos as q
    profile = q.QoSProfile(depth=7, reliability=q.ReliabilityPolicy.BEST_EFFORT,
                           durability=q.DurabilityPolicy.TRANSIENT_LOCAL)
    d = qos_mod.qos_profile_dict(profile)
    assert list(d) == ['history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan', 'liveliness',
                       'liveliness_lease_duration', 'avoid_ros_namespace_conventions']
    assert d['history'] == 'keep_last' and d['depth'] == 7
    assert d['reliability'] == 'best_effort' and d['durability'] == 'transient_local'
    assert d['liveliness'] == 'system_default' and d['deadline'] == {'sec': 0, 'nsec': 0}
    inf = qos_mod.qos_profile_dict({'deadline': q.Duration(nanoseconds=2**63 - 1)})['deadline']
    assert inf == {'sec': 9223372036, 'nsec': 854775807}
    assert qos_mod.qos_profiles(None) == [qos_mod.DEFAULT_OFFERED_QOS]
    with pytest.raises(ValueError, match='reliability'):
        qos_mod.qos_profile_dict({'reliability': 'sometimes'})
    with pytest.raises(ValueError, match='unknown QoS keys'):
        qos_mod.qos_profile_dict({'reliabilty': 'reliable'})


def test_qos_string_is_yaml_cpp_block_list():
    text = qos_mod.serialize_qos_profiles([qos_mod.qos_profile_dict()])
    assert text == textwrap.dedent('''\
        - history: unknown
          depth: 0
          reliability: reliable
          durability: volatile
          deadline:
            sec: 9223372036
            nsec: 854775807
          lifespan:
            sec: 9223372036
            nsec: 854775807
          liveliness: automatic
          liveliness_lease_duration:
            sec: 9223372036
            nsec: 854775807
          avoid_ros_namespace_conventions: false''')
    assert yaml.safe_load(text) == [qos_mod.DEFAULT_OFFERED_QOS]
    assert qos_mod.serialize_qos_profiles([]) == '[]'


def test_yaml_emitter_quotes_what_would_not_read_back():
    node = {'a': '', 'b': 'true', 'c': '12', 'd': 'x: y', 'e': None, 'f': {}, 'g': [], 'h': '/odom', 'i': 'ünï'}
    assert yaml.safe_load(dump(node)) == node
    assert dump(node).splitlines()[:3] == ['a: ""', 'b: "true"', 'c: "12"']
    assert 'e: ~' in dump(node) and 'h: /odom' in dump(node)


def test_metadata_yaml_layout_matches_rosbag2():
    topic = TopicRecord('/clock', 'rosgraph_msgs/msg/Clock', [], 'RIHS01_abc', message_count=2)
    text = metadata_file_text(bag_metadata('run_0.mcap', [topic], 100, 350))
    assert text == textwrap.dedent('''\
        rosbag2_bagfile_information:
          version: 9
          storage_identifier: mcap
          duration:
            nanoseconds: 250
          starting_time:
            nanoseconds_since_epoch: 100
          message_count: 2
          topics_with_message_count:
            - topic_metadata:
                name: /clock
                type: rosgraph_msgs/msg/Clock
                serialization_format: cdr
                offered_qos_profiles: []
                type_description_hash: RIHS01_abc
              message_count: 2
          compression_format: ""
          compression_mode: ""
          relative_file_paths:
            - run_0.mcap
          files:
            - path: run_0.mcap
              starting_time:
                nanoseconds_since_epoch: 100
              duration:
                nanoseconds: 250
              message_count: 2
          custom_data: ~
          ros_distro: jazzy''')
    empty = bag_metadata('run_0.mcap', [], None, None, custom_data={'k': 'v'})
    assert empty['starting_time'] == {'nanoseconds_since_epoch': 2**63 - 1} and empty['duration'] == {'nanoseconds': 0}
    assert yaml.safe_load(metadata_file_text(empty))['rosbag2_bagfile_information']['custom_data'] == {'k': 'v'}

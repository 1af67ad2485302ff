"""The recording's format, checked against references built independently of the recorder:
schema text byte for byte as rosbag2 (LocalMessageDefinitionSource) writes it, rebuilt from
rosbags' parse of the installed .msg files (structure) and the files themselves (text,
comments); a strict parser that matches dependency names exactly as Foxglove's does; the
RIHS01 type hashes against rosbags' hash and rclpy's endpoint info; and the file opened with
Foxglove's own TypeScript readers."""

import os
import re
import sys

import pytest

from rgpc_ros.io.recording import message_definition, read_messages
from rgpc_ros.nodes.recorder import DEFAULT_TOPICS

from foxglove_helpers import foxglove_read
from process_helpers import PAPER_FLAT
from ros_helpers import loop_run

pytestmark = pytest.mark.timeout(300)

TYPES = sorted(set(DEFAULT_TOPICS.values()))
SHARE = os.path.join(sys.prefix, 'share')
DELIM_LINE = '=' * 80


def msg_file(name):
    """Text of an installed .msg file: 'pkg/msg/T' or 'pkg/T'."""
    parts = name.split('/')
    with open(os.path.join(SHARE, parts[0], 'msg', parts[-1] + '.msg'), newline='') as fh:
        return fh.read()


def rosbags_store(types):
    """A rosbags type store holding the installed definitions of ``types`` and everything
    they use (rosbags' own .msg parser)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    from rosbags.interfaces import Nodetype
    store = get_typestore(Stores.EMPTY)
    todo, done = list(types), set()
    while todo:
        t = todo.pop()
        if t in done:
            continue
        done.add(t)
        store.register(get_types_from_msg(msg_file(t), t))
        for _name, desc in store.fielddefs[t][1]:
            while desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE):
                desc = desc[1][0]
            if desc[0] == Nodetype.NAME:
                todo.append(desc[1])
    return store


def reference_definition(store, root):
    """rosbag2's concatenation rule over rosbags' parsed structure: the .msg text, then for
    each nested message type (sorted by the name written in the field, depth first, each once)
    '\\n', 80 '=', 'MSG: pkg/Type', its .msg text."""
    from rosbags.interfaces import Nodetype
    seen = set()

    def deps(t):
        out = set()
        for _name, desc in store.fielddefs[t][1]:
            while desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE):
                desc = desc[1][0]
            if desc[0] == Nodetype.NAME:
                pkg, _msg, name = desc[1].split('/')
                out.add(f'{pkg}/{name}')         # as the installed files write the field
        return sorted(out)

    def full(t):
        text = msg_file(t)
        for d in deps(t):
            if d not in seen:
                seen.add(d)
                pkg, name = d.split('/')
                text += f'\n{DELIM_LINE}\nMSG: {d}\n' + full(f'{pkg}/msg/{name}')
        return text

    return full(root)


def strict_parse(text, root):
    """Foxglove's rule (@foxglove/rosmsg 5, ros2): split the text at the delimiter lines into
    the top-level definition and named ones; every field of a complex type must find exactly
    one definition whose name equals the field's type (``pkg/Type``; a bare ``Type`` is taken
    in the package of the definition it is in, ``root``'s for the top level) — no
    normalization."""
    parts = re.split(r'^=+\n', text, flags=re.M)
    defs = {'': parts[0]}
    for p in parts[1:]:
        first, _, body = p.partition('\n')
        m = re.fullmatch(r'MSG: (\S+)', first)
        assert m, f'delimiter not followed by "MSG: name": {first!r}'
        assert m.group(1) not in defs, f'{m.group(1)} defined twice'
        defs[m.group(1)] = body
    prim = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
            'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring', 'time', 'duration'}
    for name, body in defs.items():
        pkg = (name or root).split('/')[0]
        for line in body.splitlines():
            line = line.split('#', 1)[0].strip()
            if not line or '=' in line.split()[1 if len(line.split()) > 1 else 0]:
                continue
            typ = re.split(r'[\[<]', line.split()[0])[0]
            if typ in prim:
                continue
            if '/' not in typ:
                typ = f'{pkg}/{typ}'
            n = sum(1 for k in defs if k == typ)
            assert n == 1, (f"Expected 1 top level type definition for '{typ}' but found {n}")
    return defs


@pytest.fixture(scope='module')
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp('fmt') / 'run.mcap'
    flat = dict(PAPER_FLAT, **{'scenario.duration': 1.0})
    with loop_run(flat, law='robustified', recorder={'path': str(path)}) as run:
        run.run(timeout=60)
        endpoint_hashes = {}
        for topic, typ in DEFAULT_TOPICS.items():
            for info in run['recorder'].get_subscriptions_info_by_topic(topic):
                endpoint_hashes[typ] = str(info.topic_type_hash)
    return path, endpoint_hashes


@pytest.mark.parametrize('type_name', TYPES)
def test_schema_text_is_rosbag2s(type_name):
    store = rosbags_store([type_name])
    ours = message_definition(type_name)
    assert ours == reference_definition(store, type_name)
    # the delimiter names are those rosbags' own msgdef generator writes (its text drops the
    # comments and orders differently, so the names are compared as a set)
    ref_names = re.findall(r'^MSG: (\S+)$', store.generate_msgdef(type_name, ros_version=2)[0],
                           flags=re.M)
    names = re.findall(r'^MSG: (\S+)$', ours, flags=re.M)
    assert sorted(names) == sorted(ref_names) and len(set(names)) == len(names)
    assert all(n.count('/') == 1 for n in names), names      # pkg/Type, as in the field
    # each part is the installed file, comments kept
    parts = re.split(rf'\n{DELIM_LINE}\nMSG: \S+\n', ours)
    assert parts[0] == msg_file(type_name)
    assert parts[1:] == [msg_file(n) for n in names]
    strict_parse(ours, type_name)


def test_strict_parser_refuses_the_old_form():
    bad = message_definition('sensor_msgs/msg/JointState').replace(
        'MSG: std_msgs/Header', 'MSG: std_msgs/msg/Header')
    with pytest.raises(AssertionError, match="for 'std_msgs/Header' but found 0"):
        strict_parse(bad, 'sensor_msgs/msg/JointState')


def test_recorded_schemas_and_type_hashes(recording):
    path, endpoint_hashes = recording
    res = read_messages(str(path))
    assert res.complete
    for topic, (schema, meta) in res.channels.items():
        assert res.schemas[schema] == message_definition(schema)
        store = rosbags_store([schema])
        assert meta['topic_type_hash'] == store.hash_rihs01(schema), topic
    # rclpy's own type support says the same (endpoint info of the recorder's subscriptions)
    for typ, h in endpoint_hashes.items():
        assert h == rosbags_store([typ]).hash_rihs01(typ), typ
    assert set(endpoint_hashes) >= {'sensor_msgs/msg/JointState', 'rosgraph_msgs/msg/Clock'}
    import yaml
    bag = yaml.safe_load(res.metadata['rosbag2']['serialized_metadata'])
    for t in bag['rosbag2_bagfile_information']['topics_with_message_count']:
        tm = t['topic_metadata']
        assert tm['type_description_hash'] == res.channels[tm['name']][1]['topic_type_hash']


def test_foxglove_readers_open_the_recording(recording):
    path, _ = recording
    doc = foxglove_read(path)
    res = read_messages(str(path))
    assert doc['profile'] == 'ros2'
    counts = {}
    for m in res.messages:
        counts[m[0]] = counts.get(m[0], 0) + 1
    assert {t: c['count'] for t, c in doc['channels'].items() if c['count']} == counts
    for topic in ('/rgpc/measurement', '/rgpc/command', '/clock'):
        ch = doc['channels'][topic]
        assert ch['schema_encoding'] == 'ros2msg' and ch['encoding'] == 'cdr'
        ks = [round((s + ns * 1e-9) / 0.01) for s, ns in ch['stamps']]
        assert ks == list(range(101)), topic
        assert ch['metadata']['topic_type_hash'].startswith('RIHS01_')
    first = doc['first']['/rgpc/measurement']
    assert first['name'] == ['actuator_measured', 'actuator_true']
    assert 'rosbag2' in doc['metadata']

"""Recordings from any rig, written by INDEPENDENT writers (mcap_ros2's writer: a file;
rosbags: a rosbag2 directory) from the README's conventions only — never by this package's
recorder — then read by `rgpc replay` and `rgpc identify`.

Layouts: this package's (README "Topics, services and parameters": /rgpc/measurement
JointState [actuator_measured, actuator_true], effort = u(k − 1); /rgpc/command JointState
[actuator] position w, effort u) and a ros2_control rig's (design notes §5: /joint_states with
three joints, the actuator the second; /effort_controller/commands Float64MultiArray, no stamp,
placed by receive time).  The experiment: the paper's plant G(s) = 9000/(s³ + 30 s² + 700 s +
1000) driven open loop by a seeded PRBS (±0.5, bits of 4 samples), η ~ N(0, 0.001) on y.
Reference for identification: python-control's c2d(G, Te, 'zoh') (independent of the
package), compared up to the closed-loop bandwidth of the paper's H∞ law (|Sc| = −3 dB)."""

import json

import control
import numpy as np
import pytest
from scipy import signal

from rgpc_ros.cli import main as rgpc
from process_helpers import rgpc_process

pytestmark = pytest.mark.timeout(600)

G = control.tf([9000.0], [1.0, 30.0, 700.0, 1000.0])
N = 4000
ROS_TIME = 1_750_000_000
JOINTS = ['wrist', 'actuator_joint', 'gripper']
DROPPED = [1000, 1001, 2500, 2501, 2502]


def experiment(te, n=N, seed=0):
    """(u, y_true, y_measured) of an open-loop PRBS experiment on the true plant."""
    rng = np.random.default_rng(seed)
    bits = rng.integers(0, 2, n // 4 + 1) * 2.0 - 1.0
    u = 0.5 * np.repeat(bits, 4)[:n]
    gd = control.c2d(G, te, 'zoh')
    num, den = np.ravel(gd.num[0][0]), np.ravel(gd.den[0][0])
    b = np.concatenate([np.zeros(len(den) - len(num)), num])
    y = signal.lfilter(b, den, u)
    return u, y, y + rng.normal(0.0, np.sqrt(0.001), n)


def instants(te, base_s, jitter, n=N, seed=1):
    """Sample instants (ns): base + k·Te + a uniform jitter of ±jitter·Te."""
    rng = np.random.default_rng(seed)
    j = rng.uniform(-jitter, jitter, n) if jitter else np.zeros(n)
    return (base_s * 1e9 + (np.arange(n) + j) * te * 1e9).astype(np.int64)


def messages(layout, te, base_s=0.0, jitter=0.0, drop=(), n=N, first_k=0):
    """The loop's messages, as (topic, type, log_ns, stamp_ns or None, fields) in log order."""
    u, y, ym = experiment(te, n)
    t = instants(te, base_s, jitter, n)
    out = []
    for k in range(n):
        held = u[k - 1] if k else 0.0
        if k not in drop:
            if layout == 'rgpc':
                out.append(('/rgpc/measurement', 'sensor_msgs/msg/JointState', t[k] + 300_000,
                            t[k], dict(name=['actuator_measured', 'actuator_true'],
                                       position=[ym[k], y[k]], velocity=[],
                                       effort=[held, held])))
            else:
                out.append(('/joint_states', 'sensor_msgs/msg/JointState', t[k] + 300_000,
                            t[k], dict(name=JOINTS, position=[0.1, ym[k], -0.2],
                                       velocity=[0.0, 0.0, 0.0], effort=[1.0, 5.0, 2.0])))
        if layout == 'rgpc':
            out.append(('/rgpc/command', 'sensor_msgs/msg/JointState', t[k] + 800_000, t[k],
                        dict(name=['actuator'], position=[0.0], velocity=[], effort=[u[k]])))
        else:
            out.append(('/effort_controller/commands', 'std_msgs/msg/Float64MultiArray',
                        t[k] + 800_000, None, dict(data=[0.0, u[k], 0.0])))
    return out


def record_params(te, n, first_k=0):
    """The `rgpc` metadata record (README: the run's parameters as JSON)."""
    return {'params': json.dumps({'plant.te': te, 'scenario.duration': (first_k + n - 1) * te,
                                  'scenario.excitation.shape': 'prbs',
                                  'scenario.excitation.target': 'command',
                                  'limits.u_min': -10.0, 'limits.u_max': 10.0}),
            'law': '', 'mode': 'lock_step'}


def _typestore():
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def write_mcap_ros2(path, msgs, record=None):
    """A single MCAP file through mcap_ros2's writer (schemas: rosbags' message definitions)."""
    from mcap_ros2.writer import Writer
    ts = _typestore()
    with open(path, 'wb') as fh:
        w = Writer(fh)
        schemas = {}
        if record:
            w.add_metadata('rgpc', record)
        for topic, typ, log_ns, stamp, f in msgs:
            if typ not in schemas:
                schemas[typ] = w.register_msgdef(typ, ts.generate_msgdef(typ, ros_version=2)[0])
            if typ.endswith('JointState'):
                msg = dict(header={'stamp': {'sec': int(stamp // 10**9),
                                             'nanosec': int(stamp % 10**9)}, 'frame_id': ''},
                           **f)
            else:
                msg = {'layout': {'dim': [], 'data_offset': 0}, 'data': f['data']}
            w.write_message(topic, schemas[typ], msg, log_time=int(log_ns),
                            publish_time=int(log_ns))
        w.finish()
    return path


def write_rosbags(path, msgs):
    """A rosbag2 directory (metadata.yaml + .mcap) through rosbags' writer."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    ts = _typestore()
    T = ts.types
    conns = {}
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        for topic, typ, log_ns, stamp, f in msgs:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=ts)
            if typ.endswith('JointState'):
                msg = T[typ](header=T['std_msgs/msg/Header'](
                    stamp=T['builtin_interfaces/msg/Time'](sec=int(stamp // 10**9),
                                                           nanosec=int(stamp % 10**9)),
                    frame_id=''), name=f['name'],
                    position=np.array(f['position'], float),
                    velocity=np.array(f['velocity'], float), effort=np.array(f['effort'], float))
            else:
                msg = T[typ](layout=T['std_msgs/msg/MultiArrayLayout'](dim=[], data_offset=0),
                             data=np.array(f['data'], float))
            w.write(conns[topic], int(log_ns), ts.serialize_cdr(msg, typ))
    return path


ROS2C = ['--measurement', '/joint_states:actuator_joint', '--command',
         '/effort_controller/commands:1']

# id: writer, layout, stamp base [s], Te, jitter [Te], dropped k, rgpc record, identify order
CASES = {
    'rgpc-file-from0-record': ('mcap_ros2', 'rgpc', 0.0, 0.01, 0.0, (), True, 'auto'),
    'rgpc-file-rostime-5ms-norecord': ('mcap_ros2', 'rgpc', ROS_TIME, 0.005, 0.0, (), False,
                                       '3 3 1'),
    'rgpc-file-offset100-record': ('mcap_ros2', 'rgpc', 100.0, 0.01, 0.0, (), True, '3 3 1'),
    'rgpc-dir-offset100-5ms': ('rosbags', 'rgpc', 100.0, 0.005, 0.0, (), False, '3 3 1'),
    'rgpc-file-jitter-norecord': ('mcap_ros2', 'rgpc', ROS_TIME, 0.01, 0.2, (), False,
                                  '3 3 1'),
    'ros2c-file-from0': ('mcap_ros2', 'ros2c', 0.0, 0.01, 0.0, (), False, '3 3 1'),
    'ros2c-file-rostime-jitter-5ms': ('mcap_ros2', 'ros2c', ROS_TIME, 0.005, 0.2, (), False,
                                      'auto'),
    'ros2c-dir-rostime-jitter-10ms': ('rosbags', 'ros2c', ROS_TIME, 0.01, 0.2, (), False,
                                      'auto'),
    'ros2c-dir-offset100-5ms': ('rosbags', 'ros2c', 100.0, 0.005, 0.0, (), False, '3 3 1'),
    'ros2c-dir-dropped': ('rosbags', 'ros2c', ROS_TIME, 0.01, 0.0, DROPPED, False, 'lost'),
    'rgpc-file-dropped-record': ('mcap_ros2', 'rgpc', 0.0, 0.01, 0.0, DROPPED, True, 'lost'),
}


def make(tmp, name, writer, layout, base, te, jitter, drop, with_record):
    first_k = int(round(base / te)) if (with_record and base < 1e6) else 0
    msgs = messages(layout, te, base, jitter, drop)
    if writer == 'mcap_ros2':
        return str(write_mcap_ros2(tmp / f'{name}.mcap', msgs,
                                   record_params(te, N, first_k) if with_record else None))
    return str(write_rosbags(tmp / name, msgs))


@pytest.fixture(scope='module')
def bandwidth():
    """Closed-loop bandwidth [rad/s] of the paper's H∞ law on the true plant (|Sc| < −3 dB)."""
    from rgpc_ros.core.analysis import frequency_grid, loop_responses
    from rgpc_ros.core.config import load_yaml, validate
    from rgpc_ros.core.design import design_all
    from rgpc_ros.paths import config_path
    p = validate(load_yaml(config_path('paper.yaml')))
    d = design_all(p)
    w = frequency_grid(p['plant.te'], 800)
    sc = np.abs(loop_responses(d.laws['hinf'], d.sampled_plant, w)['Sc'])
    return float(w[np.flatnonzero(sc < 1 / np.sqrt(2))[0]])


def rel_error(doc, te, w):
    A, B = np.array(doc['discrete']['A']), np.array(doc['discrete']['B'])
    z = np.exp(1j * w * te)
    g = np.polyval(np.concatenate([[0.0], B])[::-1], 1 / z) / np.polyval(A[::-1], 1 / z)
    g0 = control.c2d(G, te, 'zoh')(z)
    return np.abs(g - g0) / np.abs(g0)


@pytest.mark.parametrize('case', list(CASES))
def test_foreign_recording(case, tmp_path, capsys, bandwidth):
    writer, layout, base, te, jitter, drop, with_record, order = CASES[case]
    path = make(tmp_path, case, writer, layout, base, te, jitter, drop, with_record)
    mapping = ROS2C if layout == 'ros2c' else []
    # replay: the sample count and the gaps, exact
    assert rgpc(['replay', path, '--json', *mapping]) == 0, capsys.readouterr().err
    run = next(iter(json.loads(capsys.readouterr().out)['runs'].values()))
    assert run['expected_samples'] == N
    assert run['samples'] == N - len(drop)
    assert run['read']['te'] == pytest.approx(te, rel=1e-6)
    assert run['read']['te_source'] == ('rgpc record' if with_record else
                                        'inferred from the ' + ('/joint_states' if layout ==
                                                                'ros2c' else
                                                                '/rgpc/measurement') +
                                        ' stamps')
    assert run['missing']['measurement'] == len(drop)
    assert run['missing']['command'] == 0
    first = 10000 if (with_record and base == 100.0) else 0
    assert run['missing_ranges']['measurement'] == (
        [[first + 1000, first + 1001], [first + 2500, first + 2502]] if drop else [])
    assert run['complete'] == (not drop)
    assert run['read']['jitter_te']['measurement']['max'] <= max(jitter, 1e-6) + 0.01
    # identify: within 5 % of the true plant up to the closed-loop bandwidth, or the refusal
    args = ['identify', path, '--json', *mapping]
    if order == 'lost':
        assert rgpc(args) == 2
        err = capsys.readouterr().err.strip()
        assert err.count('\n') == 0 and f'lost samples: 5 of {N}' in err, err
        return
    if order != 'auto':
        args += ['--order', *order.split()]
    assert rgpc(args) == 0, capsys.readouterr().err
    doc = json.loads(capsys.readouterr().out)
    assert not doc['closed_loop']
    assert doc['experiment_known_by'] == ("the recording's rgpc record" if with_record else
                                          doc['experiment_known_by'])
    if not with_record:
        assert doc['experiment_known_by'].startswith('inferred') and not doc['recorded_plant']
    w = np.logspace(-1, np.log10(bandwidth), 60)
    err = rel_error(doc, te, w)
    assert np.max(err) < 0.05, (case, doc['order'], float(np.max(err)))
    if order == 'auto':
        assert doc['order']['na'] == 3, doc['order']
    print(f'{case}: order {doc["order"]}, fit {doc["validation"]["fit_pct"]:.2f} %, '
          f'max rel error {np.max(err):.4f} up to {bandwidth:.1f} rad/s')


def test_the_identified_yaml_has_no_recorded_plant_without_a_record(tmp_path, capsys):
    import yaml
    path = make(tmp_path, 'rig', 'rosbags', 'ros2c', ROS_TIME, 0.01, 0.0, (), False)
    out = tmp_path / 'id.yaml'
    assert rgpc(['identify', path, *ROS2C, '--order', '3', '3', '1', '--out', str(out)]) == 0
    text = capsys.readouterr().out
    assert 'inferred: no reference in the recording' in text
    doc = yaml.safe_load(out.read_text())
    assert 'plant' not in doc and 'plant' in doc['/**']['ros__parameters']


@pytest.fixture(scope='module')
def rig(tmp_path_factory):
    d = tmp_path_factory.mktemp('rig')
    return make(d, 'rig', 'mcap_ros2', 'ros2c', ROS_TIME, 0.005, 0.0, (), False)


@pytest.mark.parametrize('argv, match', [
    ([], 'no loop topics: /rgpc/measurement is not in the recording (topics: '
         '/effort_controller/commands (std_msgs/msg/Float64MultiArray), /joint_states'),
    (['--measurement', '/joint_states:elbow', '--command', '/effort_controller/commands:1'],
     "no joint 'elbow' in /joint_states (joints: wrist, actuator_joint, gripper)"),
    (['--measurement', '/joint_states', '--command', '/effort_controller/commands:1'],
     '/joint_states carries wrist, actuator_joint, gripper: say which'),
    (['--measurement', '/joint_states:actuator_joint', '--command',
      '/effort_controller/commands:7'], "no index '7' in /effort_controller/commands (data "
                                        'of length 3)'),
    ([*ROS2C, '--te', '0.01'], 'Te: --te says 0.01 s but the /joint_states stamps are '
                               '0.005 s apart'),
])
def test_bad_mappings_one_line(rig, argv, match, capsys):
    for cmd in ('replay', 'identify'):
        assert rgpc([cmd, rig, *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count('\n') == 0 and match in err, err


def test_jitter_beyond_the_limit_refused(tmp_path, capsys):
    path = make(tmp_path, 'shaky', 'mcap_ros2', 'ros2c', ROS_TIME, 0.01, 0.45, (), False)
    for cmd in ('replay', 'identify'):
        assert rgpc([cmd, path, *ROS2C]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count('\n') == 0 and 'jitter beyond the limit' in err and '·Te' in err, err


def test_te_not_determinable(tmp_path, capsys):
    msgs = messages('ros2c', 0.01, ROS_TIME, n=2)
    path = str(write_mcap_ros2(tmp_path / 'two.mcap', msgs))
    assert rgpc(['replay', path, *ROS2C]) == 2
    err = capsys.readouterr().err.strip()
    assert 'Te not determinable' in err and 'give --te SECONDS' in err
    assert rgpc(['replay', path, *ROS2C, '--te', '0.01', '--json']) == 0
    assert next(iter(json.loads(capsys.readouterr().out)['runs'].values()))['samples'] == 2


def test_an_rgpc_run_at_5ms_without_record_is_not_halved(tmp_path, capsys):
    """Issue 21 item 2: Te inferred, not the default 10 ms (was: 2001 samples, 'complete')."""
    path = make(tmp_path, 'fast', 'mcap_ros2', 'rgpc', 0.0, 0.005, 0.0, (), False)
    assert rgpc(['replay', path, '--json']) == 0
    run = next(iter(json.loads(capsys.readouterr().out)['runs'].values()))
    assert run['samples'] == run['expected_samples'] == N and run['read']['te'] == 0.005


# -- issue 26: two runs in one file, two commands for one sample ---------------------------------
def test_two_runs_in_one_file(tmp_path, capsys):
    """A plant restarted: k = 0 … 999, then the stamps (and /clock) from 0 again, 1500 samples."""
    a = messages('rgpc', 0.01, 0.0, n=1000)
    later = a[-1][2] + 5 * 10**9
    b = [(t, ty, lg + later, st, f) for t, ty, lg, st, f in messages('rgpc', 0.01, 0.0, n=1500)]
    path = str(write_mcap_ros2(tmp_path / 'two_runs.mcap', a + b, record_params(0.01, 1500)))
    assert rgpc(['replay', path]) == 0
    out = capsys.readouterr().out
    assert 'the recording holds 2 runs' in out and 'analysing run 2' in out
    assert rgpc(['replay', path, '--json']) == 0
    run = next(iter(json.loads(capsys.readouterr().out)['runs'].values()))
    assert run['samples'] == 1500 and len(run['read']['runs']) == 2 and not run['complete']
    assert rgpc(['replay', path, '--json', '--run', '1']) == 0
    run = next(iter(json.loads(capsys.readouterr().out)['runs'].values()))
    assert run['samples'] == 1000 and run['read']['run'] == 1


def test_two_commands_for_one_sample_use_the_applied(tmp_path, capsys):
    """A second controller answers samples 300 … 799 too (later, other values); the plant
    applied the first (its measurement's effort says so): replay names it and uses it."""
    msgs = messages('rgpc', 0.01, 0.0, n=1200)
    u, _, _ = experiment(0.01, 1200)
    extra = [('/rgpc/command', 'sensor_msgs/msg/JointState', st + 900_000, st,
              dict(name=['actuator'], position=[0.0], velocity=[], effort=[50.0 + k]))
             for k, st in enumerate(instants(0.01, 0.0, 0.0, 1200)) if 300 <= k < 800]
    msgs = sorted(msgs + extra, key=lambda m: m[2])
    path = str(write_mcap_ros2(tmp_path / 'two_controllers.mcap', msgs))
    assert rgpc(['replay', path]) == 0
    out = capsys.readouterr().out
    assert 'two commands for 500 sample(s)' in out
    assert rgpc(['replay', path, '--json']) == 0
    run = next(iter(json.loads(capsys.readouterr().out)['runs'].values()))
    assert run['read']['double_commands'] == 500 and not run['complete']
    assert run['metrics']['max_u2'] == pytest.approx(0.25)      # the applied: ±0.5, not 50+


# -- bounded memory ----------------------------------------------------------------------------
def test_60000_samples_at_ros_time_in_bounded_memory(tmp_path):
    """Issue 21 item 1: stamps at 1.75e9 s made replay and identify allocate by the stamp's
    value (20 GB in 60 s).  Peak RSS of each command's own process (os.wait4), < 500 MB, and
    its wall time < 60 s."""
    n = 60_000
    path = str(write_mcap_ros2(tmp_path / 'long.mcap',
                               messages('ros2c', 0.005, ROS_TIME, jitter=0.2, n=n)))
    figures = {}
    for cmd, extra in (('replay', []), ('identify', ['--auto'])):
        code, rss, wall, err = rgpc_process([cmd, path, *ROS2C, '--json', *extra])
        figures[cmd] = (rss, wall)
        assert code == 0, err
        assert rss < 500 and wall < 60, (cmd, rss, wall)
    print('60 000 samples at 1.75e9 s:', {k: f'{r:.0f} MB, {t:.1f} s'
                                          for k, (r, t) in figures.items()})


def test_a_rig_recordings_edges_are_not_losses(tmp_path, capsys):
    """A rig's recording as a live one is: the rig's state for 50 samples before the first
    command and 30 after the last (the experiment started and stopped while the rig ran), and
    one state missing inside.  The run is the span both cover, its edges said in one line;
    the sample missing inside it is still a loss."""
    te = 0.01
    msgs = messages('ros2c', te, ROS_TIME)
    t = instants(te, ROS_TIME, 0.0, N + 80)
    state = [m for m in msgs if m[0] == '/joint_states'][0]

    def state_at(i):
        return (state[0], state[1], t[i] + 300_000, t[i], dict(state[4], position=[0.1, 0.0,
                                                                                   -0.2]))
    shifted = [(tp, ty, log + 50 * 10**7, None if st is None else st + 50 * 10**7, f)
               for tp, ty, log, st, f in msgs]
    edged = [state_at(i) for i in range(50)] + shifted + [state_at(N + 50 + i)
                                                          for i in range(30)]
    path = str(write_mcap_ros2(tmp_path / 'edged.mcap', edged))
    assert rgpc(['replay', path, '--json', *ROS2C]) == 0, capsys.readouterr().err
    run = next(iter(json.loads(capsys.readouterr().out)['runs'].values()))
    assert run['samples'] == run['expected_samples'] == N and run['complete']
    assert 'outside the span both cover (not counted as missing): 50 at the start, 30 at ' \
        'the end' in json.dumps(run)
    assert rgpc(['identify', path, *ROS2C, '--order', '3', '3', '1', '--json']) == 0
    assert json.loads(capsys.readouterr().out)['samples'] == N
    inner = [m for m in edged if not (m[0] == '/joint_states' and m[3] == t[50 + 1000])]
    path = str(write_mcap_ros2(tmp_path / 'inner.mcap', inner))
    assert rgpc(['identify', path, *ROS2C, '--order', '3', '3', '1']) == 2
    assert f'lost samples: 1 of {N}' in capsys.readouterr().err

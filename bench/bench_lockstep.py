"""Lock-step loop rate over ROS against ping-pongs of the middleware, same executor, same run.

    .venv/bin/python bench/bench_lockstep.py [--repeats 3] [--seconds 3] [--duration 20]
                                             [--executors events single] [--no-entry-point]

Baselines (two nodes in one process bouncing one message, spun like the loop is):

* ``JointState``: the loop's own message type, a new two-joint JointState built and stamped
  at every hop (what a sample's measurement and command are);
* ``Float64``: std_msgs/Float64, the middleware's ceiling.

Measured, through what the user runs:

* ``LoopRun`` (what rgpc_loop, the demo and the tests run): the paper's loop (plant,
  disturbance, design server, controller) with and without the recorder, steps/s from the
  plant's sample count over wall time; and with ``recorder_node`` in a process of its own
  (events executor; the recorder's work off the loop's core and GIL);
* ``rgpc_loop`` as a process (``RGPC_LOOP_RECORD=1``, events executor): steps/s from the
  recording's receive times of /rgpc/command.

First the per-sample costs the profile names, each measured alone (µs).  Prints the medians
of ``--repeats`` runs and the ratios loop / JointState ping-pong (issue 24's goal: ≥ 0.8
with the recorder, ≥ 0.9 without) and loop / Float64 ping-pong.  The machine may be shared:
compare only figures of one run.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time

import common  # noqa: F401  (sets the environment first)

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def ping_pong(kind, seconds, joint_state=False):
    """Round trips/s of two nodes bouncing one message (a fresh, stamped two-joint JointState
    per hop with ``joint_state``, else the same Float64), for ``seconds``."""
    from rclpy.node import Node
    from rclpy.task import Future
    from builtin_interfaces.msg import Time
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    from rgpc_ros.nodes.qos import LOOP_QOS
    ctx = common.context()
    a, b = Node('ping', context=ctx), Node('pong', context=ctx)
    n = [0]
    typ = JointState if joint_state else Float64

    def make(m):
        if not joint_state:
            return m
        k = n[0]
        out = JointState(name=['a', 'b'], position=[m.position[0], 1.0],
                         effort=[m.effort[0], 0.0])
        out.header.stamp = Time(sec=k // 100, nanosec=(k % 100) * 10_000_000)
        return out

    pub_a = a.create_publisher(typ, '/bench/ping', LOOP_QOS)
    pub_b = b.create_publisher(typ, '/bench/pong', LOOP_QOS)
    b.create_subscription(typ, '/bench/ping', lambda m: pub_b.publish(make(m)), LOOP_QOS)
    done = Future()
    t_end = [0.0]

    def back(m):
        n[0] += 1
        if n[0] % 256 == 0 and time.monotonic() > t_end[0]:
            done.set_result(n[0])
            return
        pub_a.publish(make(m))
    a.create_subscription(typ, '/bench/pong', back, LOOP_QOS)
    ex = common.executor(kind, ctx)
    ex.add_node(a)
    ex.add_node(b)
    t0 = time.monotonic()
    while pub_a.get_subscription_count() == 0 or pub_b.get_subscription_count() == 0:
        ex.spin_once(timeout_sec=0.01)
        if time.monotonic() - t0 > 10:
            raise RuntimeError('ping-pong peers did not match')
    first = JointState(name=['a', 'b'], position=[0.0, 1.0], effort=[0.0, 0.0]) \
        if joint_state else Float64(data=1.0)
    t0 = time.monotonic()
    t_end[0] = t0 + seconds
    pub_a.publish(first)
    ex.spin_until_future_complete(done, timeout_sec=seconds + 30)
    rate = n[0] / (time.monotonic() - t0)
    a.destroy_node()
    b.destroy_node()
    ex.shutdown()
    ctx.try_shutdown()
    return rate


def paper_flat(duration):
    from rgpc_ros.core.config import load_yaml
    from rgpc_ros.paths import config_path
    return dict(load_yaml(config_path('paper.yaml')), **{'scenario.duration': duration})


def _run_rate(run):
    """Spin a LoopRun to its end; its steps/s from its first sample on."""
    plant = run['plant']
    while plant.k == 0:
        run.executor.spin_once(timeout_sec=0.01)
    t0, k0 = time.monotonic(), plant.k
    run.spin(timeout=600)
    return (plant.k - k0) / (time.monotonic() - t0)


def loop(kind, duration, record=True):
    """Steps/s of a LoopRun of the paper's loop (the rate from its first sample on)."""
    tmp = tempfile.mkdtemp()
    with common.loop_run(paper_flat(duration),
                         executor='single_threaded' if kind == 'single' else kind,
                         recorder={'path': f'{tmp}/bench.mcap'} if record else None) as run:
        rate = _run_rate(run)
        if record:
            run.drain_recorder()
        return rate


def loop_recorder_process(duration):
    """Steps/s of a LoopRun whose recorder is ``recorder_node`` in a process of its own (the
    plant waits for it as for an in-process one), so that the recorder's callbacks and MCAP
    writes run on the other core, outside the loop's GIL."""
    from rgpc_ros.nodes.loop import LoopRun
    tmp = tempfile.mkdtemp()
    ctx = common.context()
    with open(os.path.join(tmp, 'recorder.log'), 'w') as log:
        rec = subprocess.Popen(
            [sys.executable, '-m', 'rgpc_ros.nodes.recorder', '--ros-args', '--params-file',
             os.path.join(ROOT, 'config', 'paper.yaml'), '-p', f'path:={tmp}/bench.mcap'],
            env=common.node_env(ctx.get_domain_id()),
            cwd=tmp, stdout=log, stderr=subprocess.STDOUT)
        try:
            with LoopRun(paper_flat(duration), context=ctx, watchers=('recorder',)) as run:
                rate = _run_rate(run)
            rec.wait(timeout=120)      # it closes its file on the plant's run complete
        finally:
            if rec.poll() is None:
                rec.kill()
    with open(os.path.join(tmp, 'recorder.log')) as fh:
        text = fh.read()
    if 'messages lost: 0' not in text:
        raise RuntimeError(f'the recorder process lost messages or failed:\n{text[-1500:]}')
    return rate


def entry_point(duration):
    """Steps/s of ``rgpc_loop`` run as a user runs it (its own process, RGPC_LOOP_RECORD=1),
    from the recording's receive times of the commands."""
    from rgpc_ros.io.recording import read_messages
    from rgpc_ros.domains import claim_domain_id, release_domain_id
    from rgpc_ros.interface import COMMAND
    domain = claim_domain_id()
    tmp = tempfile.mkdtemp()
    try:
        env = common.node_env(domain, RGPC_LOOP_RECORD='1')
        subprocess.run([sys.executable, '-m', 'rgpc_ros.nodes.loop', '--ros-args',
                        '--params-file', os.path.join(ROOT, 'config', 'paper.yaml'),
                        '-p', f'scenario.duration:={float(duration)}'],
                       cwd=tmp, env=env, check=True, timeout=600,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    finally:
        release_domain_id(domain)
    path = next(os.path.join(d, f) for d, _, fs in os.walk(tmp) for f in fs
                if f.endswith('.mcap'))
    t = sorted(m[2] for m in read_messages(path).messages if m[0] == COMMAND)
    return (len(t) - 1) / ((t[-1] - t[0]) * 1e-9)


def per_sample_costs(n=20000):
    """µs per call of what one lock-step sample does in Python, each measured alone (the
    profile's items): {item: µs}, the least of 5 rounds of n/5 calls (a shared machine only
    ever adds time)."""
    import copy
    import io
    import warnings
    warnings.filterwarnings('ignore')
    from mcap.writer import CompressionType, Writer
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    from rgpc_ros.core.config import validate
    from rgpc_ros.core.design import design_all, scenario_from
    from rgpc_ros.core.plant import ZOHSimulator
    from rgpc_ros.core.simulate import seed_at_rest
    from rgpc_ros.core.switching import LatentBank, LawSwitcher
    from rgpc_ros.nodes.wire import MEASUREMENT_LAYOUT
    p = validate(paper_flat(5.0))
    d, sc = design_all(p), scenario_from(p)

    def timed(f):
        best = float('inf')
        for _ in range(5):
            t0 = time.perf_counter()
            for k in range(n // 5):
                f(k)
            best = min(best, (time.perf_counter() - t0) / (n // 5) * 1e6)
        return best
    rts = {}
    for name, law in d.laws.items():
        rt = law.runtime()
        seed_at_rest(rt, sc, d.te, rt.lead)
        rts[name] = rt
    out = {}
    sw = LawSwitcher(rts, 'robustified')
    out['controller: every served law (LawSwitcher.step, 4 laws)'] = timed(
        lambda k: sw.step(0.5, lambda lead: sc.reference_preview(k, d.te, lead)))
    for name, rt in rts.items():
        out[f'  {name} alone (RuntimeLaw.step)'] = timed(lambda k, rt=rt: rt.step(0.5, 1.0))
    latent = [copy.deepcopy(rt) for n, rt in sw.laws.items() if n != 'robustified']
    bank = LatentBank(copy.deepcopy(latent))
    out['  the 3 latent laws, each tracked (RuntimeLaw.track)'] = timed(
        lambda k: [rt.track(0.5, 1.0, 0.1) for rt in latent])
    out['  the same tracked together (LatentBank.track)'] = timed(
        lambda k: bank.track(0.5, lambda lead: 1.0, 0.1))
    sim = ZOHSimulator(d.plant, d.te)
    out['plant: exact ZOH step (advance + output)'] = timed(
        lambda k: (sim.advance(0.1), sim.output()))
    data = MEASUREMENT_LAYOUT.pack(1, 2, (0.1, 0.2), (), (0.3, 0.3))
    out['CDR pack + read of a measurement (rgpc_ros.cdr)'] = timed(
        lambda k: MEASUREMENT_LAYOUT.unpack(MEASUREMENT_LAYOUT.pack(1, k, (0.1, 0.2), (),
                                                                    (0.3, 0.3))))
    out['rclpy: build a JointState (the ping-pong, per hop)'] = timed(
        lambda k: JointState(name=['a', 'b'], position=[0.1, 0.2], effort=[0.0, 0.0]))
    out['rclpy: deserialize a JointState (the ping-pong, per hop)'] = timed(
        lambda k: deserialize_message(data, JointState))
    w = Writer(io.BytesIO(), chunk_size=32 * 1024, compression=CompressionType.ZSTD)
    w.start(profile='ros2', library='bench')
    cid = w.register_channel(topic='/m', message_encoding='cdr', schema_id=w.register_schema(
        name='sensor_msgs/msg/JointState', encoding='ros2msg', data=b''))
    out['recorder: MCAP add_message (per recorded message)'] = timed(
        lambda k: w.add_message(channel_id=cid, log_time=k, data=data, publish_time=k,
                                sequence=k))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--seconds', type=float, default=3.0, help='ping-pong measuring time')
    ap.add_argument('--duration', type=float, default=20.0, help='simulated loop seconds')
    ap.add_argument('--executors', nargs='+', default=['events', 'single'])
    ap.add_argument('--no-entry-point', action='store_true', help='skip the rgpc_loop process')
    ap.add_argument('--costs', action='store_true', help='only the per-sample costs')
    args = ap.parse_args()
    print('per-sample costs, each measured alone (µs per call, least of 5 rounds):')
    for item, us in per_sample_costs().items():
        print(f'  {item:58s} {us:7.2f}')
    if args.costs:
        return
    r = args.repeats
    for kind in args.executors:
        # interleaved, so that a change of the machine's load hits every figure alike
        pj, pf, lp, lp0, ep, lpp = [], [], [], [], [], []
        for _ in range(r):
            pj.append(ping_pong(kind, args.seconds, joint_state=True))
            pf.append(ping_pong(kind, args.seconds))
            lp.append(loop(kind, args.duration))
            lp0.append(loop(kind, args.duration, record=False))
            if kind == 'events':
                lpp.append(loop_recorder_process(args.duration))
            if kind == 'events' and not args.no_entry_point:
                ep.append(entry_point(args.duration))
        mj, mf, ml, ml0 = (common.median(x) for x in (pj, pf, lp, lp0))
        print(f'{kind} executor, medians of {r}: ping-pong JointState {mj:7.0f} round trips/s, '
              f'Float64 {mf:7.0f}', flush=True)
        print(f'  LoopRun + recorder   {ml:7.0f} steps/s: {ml / mj:.3f} × JointState '
              f'ping-pong (goal ≥ 0.8), {ml / mf:.3f} × Float64')
        print(f'  LoopRun, no recorder {ml0:7.0f} steps/s: {ml0 / mj:.3f} × JointState '
              f'ping-pong (goal ≥ 0.9), {ml0 / mf:.3f} × Float64')
        if lpp:
            mp = common.median(lpp)
            print(f'  LoopRun + recorder_node process {mp:7.0f} steps/s: {mp / mj:.3f} × '
                  f'JointState ping-pong ({mp / ml:.3f} × the in-process recorder)')
        if ep:
            me = common.median(ep)
            print(f'  rgpc_loop process + recorder {me:7.0f} steps/s (from the recording): '
                  f'{me / mj:.3f} × JointState ping-pong, {me / mf:.3f} × Float64')
        print(f'  runs: JointState {[round(x) for x in pj]}, Float64 {[round(x) for x in pf]}, '
              f'loop+rec {[round(x) for x in lp]}, loop {[round(x) for x in lp0]}'
              + (f', loop+recorder process {[round(x) for x in lpp]}' if lpp else '')
              + (f', rgpc_loop {[round(x) for x in ep]}' if ep else ''), flush=True)


if __name__ == '__main__':
    main()

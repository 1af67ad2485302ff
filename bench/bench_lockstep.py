"""Lock-step loop rate over ROS against a raw rclpy ping-pong, same executor, same run.

    .venv/bin/python bench/bench_lockstep.py [--repeats 3] [--seconds 5]

Prints steps/s of the full loop (plant, disturbance, design server, controller, recorder on)
and round trips/s of two in-process nodes bouncing a std_msgs/Float64, for each executor
class, with the ratio loop/ping-pong (median of the repeats).
"""

import argparse
import tempfile
import time

import common  # noqa: F401  (sets the environment first)


def ping_pong(kind, seconds):
    """Round trips/s of two nodes bouncing one message; spun like the loop is
    (spin_until_future_complete), for ``seconds``."""
    from rclpy.node import Node
    from rclpy.task import Future
    from std_msgs.msg import Float64
    from rgpc_ros.nodes.qos import LOOP_QOS
    ctx = common.context()
    a, b = Node('ping', context=ctx), Node('pong', context=ctx)
    n = [0]
    pub_a = a.create_publisher(Float64, '/bench/ping', LOOP_QOS)
    pub_b = b.create_publisher(Float64, '/bench/pong', LOOP_QOS)
    b.create_subscription(Float64, '/bench/ping', lambda m: pub_b.publish(m), LOOP_QOS)

    done = Future()
    t_end = [0.0]

    def back(m):
        n[0] += 1
        if n[0] % 256 == 0 and time.monotonic() > t_end[0]:
            done.set_result(n[0])
            return
        pub_a.publish(m)
    a.create_subscription(Float64, '/bench/pong', back, LOOP_QOS)
    ex = common.executor(kind, ctx)
    ex.add_node(a)
    ex.add_node(b)
    t0 = time.monotonic()
    while pub_a.get_subscription_count() == 0 or pub_b.get_subscription_count() == 0:
        ex.spin_once(timeout_sec=0.01)
        if time.monotonic() - t0 > 10:
            raise RuntimeError('ping-pong peers did not match')
    t0 = time.monotonic()
    t_end[0] = t0 + seconds
    pub_a.publish(Float64(data=1.0))
    ex.spin_until_future_complete(done, timeout_sec=seconds + 30)
    rate = n[0] / (time.monotonic() - t0)
    a.destroy_node()
    b.destroy_node()
    ex.shutdown()
    ctx.try_shutdown()
    return rate


def loop(kind, duration, record=True):
    from rgpc_ros.core.config import load_yaml
    from rgpc_ros.paths import config_path
    flat = dict(load_yaml(config_path('paper.yaml')), **{'scenario.duration': duration})
    tmp = tempfile.mkdtemp()
    with common.loop_run(flat, executor='single_threaded' if kind == 'single' else kind,
                         recorder={'path': f'{tmp}/bench.mcap'} if record else None) as run:
        plant = run['plant']
        while plant.k == 0:
            run.executor.spin_once(timeout_sec=0.01)
        t0, k0 = time.monotonic(), plant.k
        run.spin(timeout=600)
        return (plant.k - k0) / (time.monotonic() - t0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--seconds', type=float, default=3.0, help='ping-pong measuring time')
    ap.add_argument('--duration', type=float, default=20.0, help='simulated loop seconds')
    args = ap.parse_args()
    for kind in ('events', 'single'):
        pp = [ping_pong(kind, args.seconds) for _ in range(args.repeats)]
        lp = [loop(kind, args.duration) for _ in range(args.repeats)]
        lp0 = [loop(kind, args.duration, record=False) for _ in range(args.repeats)]
        mp, ml, ml0 = common.median(pp), common.median(lp), common.median(lp0)
        print(f'{kind:7s} ping-pong {mp:9.0f} round trips/s | loop+recorder {ml:8.0f} steps/s '
              f'(ratio {ml / mp:.3f}) | loop without recorder {ml0:8.0f} steps/s '
              f'(ratio {ml0 / mp:.3f}) | paper 5 s run ≈ {501 / ml:.3f} s', flush=True)


if __name__ == '__main__':
    main()

"""The ros2_control profile's sampling (:class:`rgpc_ros.nodes.rig_io.RigIO`) over real rclpy,
in-process: which state each sample takes and how many samples it counts.

``trigger: timer`` on a rig publishing at Te: before, a tick that came before the rig's state
of the same instant sampled the previous state again (a stalled rig: several times), and the
laws, designed for Te, answered the stale y with a sample-to-sample swing of u — seen after a
re-activation on a 100 Hz rig under load, 0.36–0.77 per sample where 0.01 was ordinary (51 of
560 samples taken from a state already used).  Now a sample is taken only from a state newer
than the last sample's, and samples are counted by the state stamps, as with ``trigger:
measurement``.

The node's own timer is given a period (Te = 1000 s) it never reaches in the test; the test
calls the timer's callback itself, at the instants it chooses relative to the states."""

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from rgpc_ros.interface import set_stamp
from rgpc_ros.nodes.rig_io import RIG_COMMAND_QOS, RIG_STATE_QOS, RigEnd, RigIO
from rgpc_ros.validation import Refusals

from ros_helpers import executor_for, new_context, wait_for

pytestmark = pytest.mark.timeout(60)

TE = 1000.0                     # s: the node's timer never fires by itself here
K0 = 12                         # the rig's first sample (ROS time: not 0)


class Bench:
    """A RigIO on a node of its own, and a rig's /joint_states publisher."""

    def __init__(self, trigger):
        self.ctx = new_context()
        self.node = Node('rig_io_test', context=self.ctx, parameter_overrides=[
            Parameter('trigger', value=trigger), Parameter('joint', value='boom')])
        self.samples = []       # (y, step) per sample
        self.io = RigIO(self.node, TE, 100.0, Refusals(), lambda y, step:
                        self.samples.append((y, step)))
        self.io.start()
        self.rig = Node('rig', context=self.ctx)
        self.pub = self.rig.create_publisher(JointState, '/joint_states', RIG_STATE_QOS)
        self.ex = executor_for(self.ctx, [self.node, self.rig])
        assert wait_for(self.ex, lambda: self.pub.get_subscription_count() >= 1, 10)

    def state(self, k):
        """The rig's state of its sample k (y = k), stamped K0 + k periods, taken in."""
        msg = JointState(name=['base', 'boom'], position=[0.5, float(k)])
        set_stamp(msg.header.stamp, K0 + k, TE)
        before = self.io.newest
        self.pub.publish(msg)
        assert wait_for(self.ex, lambda: self.io.newest is not before, 5)

    def tick(self):
        self.io._on_timer()

    def close(self):
        self.ctx.try_shutdown()


@pytest.fixture
def bench(request):
    b = Bench(request.param)
    yield b
    b.close()


@pytest.mark.parametrize('bench', ['timer'], indirect=True)
def test_timer_takes_each_state_once_and_counts_by_the_stamps(bench):
    bench.state(0)
    bench.tick()
    assert bench.samples == [(0.0, 1)]
    bench.tick()                     # the rig's next state is not in yet: no sample now …
    assert bench.samples == [(0.0, 1)]
    bench.state(1)                   # … it is taken when it comes
    assert bench.samples == [(0.0, 1), (1.0, 1)]
    bench.state(2)                   # the next tick on time, after the rig's next state
    bench.tick()
    assert bench.samples[2:] == [(2.0, 1)]
    for k in (3, 4, 5):              # three states before a tick (this node stalled, or the
        bench.state(k)               # states came late): one sample, three samples on
    bench.tick()
    assert bench.samples[3:] == [(5.0, 3)]
    assert all(s[0] != t[0] for s, t in zip(bench.samples, bench.samples[1:]))


@pytest.mark.parametrize('bench', ['measurement'], indirect=True)
def test_measurement_takes_every_state(bench):
    for k in (0, 1, 3):
        bench.state(k)
    assert bench.samples == [(0.0, 1), (1.0, 1), (3.0, 2)]


def test_the_rig_end_takes_checked_commands_at_the_joints_place():
    """plant_node's profile (RigEnd): u at the joint's place of ``command_joints``; a command
    of the wrong length, a NaN, one beyond the limits is refused, counted by reason, and the
    rig holds the last good one (nothing reaches the plant)."""
    ctx = new_context()
    try:
        node = Node('rig_end_test', context=ctx, parameter_overrides=[
            Parameter('joint', value='boom'), Parameter('command_joints', value=['grip', 'boom'])])
        got, refusals = [], Refusals()
        end = RigEnd(node, 0.01, (-5.0, 5.0, 10.0), refusals, got.append)
        ctl = Node('controller', context=ctx)
        pub = ctl.create_publisher(Float64MultiArray, '/effort_controller/commands',
                                   RIG_COMMAND_QOS)
        ex = executor_for(ctx, [node, ctl])
        assert wait_for(ex, lambda: pub.get_subscription_count() >= 1, 10)
        for data in ([0.25, 1.5], [1.5], [0.25, 1.5, 0.0], [0.25, float('nan')],
                     [0.25, 7.0], [0.3, -2.0]):
            pub.publish(Float64MultiArray(data=data))
        assert wait_for(ex, lambda: len(got) == 2 and refusals.total == 4, 5), \
            (got, refusals.as_dict())
        assert got == [1.5, -2.0]
        assert {k: v for k, v in refusals.as_dict().items() if v} == {
            'refused.command.lengths': 2, 'refused.command.non_finite': 1,
            'refused.command.out_of_bounds': 1}
        msg = end.state(3, 0.9, 1.5)
        assert (list(msg.name), msg.position[0], msg.effort[0]) == (['boom'], 0.9, 1.5)
        assert (msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec) - end.t0_ns == \
            30_000_000
    finally:
        ctx.try_shutdown()


def test_command_joints_that_do_not_name_the_joint_are_refused_at_both_ends():
    """The one check both ends share (declare_topics): a command vector without the joint's
    place cannot be written or read."""
    ctx = new_context()
    try:
        for make in (lambda n: RigIO(n, 0.01, 100.0, Refusals(), lambda y, step: None),
                     lambda n: RigEnd(n, 0.01, (-5.0, 5.0, 10.0), Refusals(), print)):
            node = Node('rig_end_check', context=ctx, parameter_overrides=[
                Parameter('joint', value='boom'), Parameter('command_joints', value=['a', 'b'])])
            with pytest.raises(ValueError, match=r"do not name joint 'boom'"):
                make(node)
            node.destroy_node()
    finally:
        ctx.try_shutdown()

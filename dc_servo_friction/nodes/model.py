"""The `model` node: the no-load loop of Fig. 1, upper half (core.noload.NoLoadLoop), on ROS topics.

The no-load loop depends on the reference only (T_load = 0, its own controller, the same
one-period delay), so its sample j is a deterministic function of j. The node keeps it off the
critical path by running ``timing.model_lead`` samples ahead: when ``drive/state`` says sample k
is due, it computes and publishes samples up to k + lead on ``model/state`` (theta_0, omega_0,
effort i_A0) and ``model/command`` (effort u_A0), all stamped with their own sample time. The
controller therefore finds model sample k before drive sample k arrives and never waits for it;
in real time samples 0..lead are published as soon as the node is ready, before the drive's sample
0 (in lock-step with the drive's sample 0, so a recorder started after the model still gets them). In real
time the publishing happens ``timing.phase`` of a period after the drive's sample, off the
critical path (drive -> controller -> drive). It follows the drive as every follower does
(nodes.follower). A model that cannot keep up in real time (an overloaded machine) publishes at most
``timing.follower_max_lag`` samples behind the drive: older samples are computed but not published,
counted as ``skipped_samples`` in diagnostics, and show as missing samples in the recorder.

A model started late, or restarted, replays samples 0..k-1 unpublished (microseconds each) and
then publishes from k on, so its samples are always those of a model that ran from sample 0. A
drive restart (stamps back to the start) resets it. A runtime parameter change replays the loop
from sample 0 with the new values (the model is a function of the configuration and the sample),
from the sample the change applies from (core.switch) on; the samples before it stay those of the
old values.
The experiment keys it shares with the controller are the controller's: the model takes the
controller's values at start and after every change, and refuses a set of them on itself
(nodes.owner).
"""

from __future__ import annotations

import sys

from sensor_msgs.msg import JointState

from dc_servo_friction.core.engine import gain_for
from dc_servo_friction.core.noload import NoLoadLoop
from dc_servo_friction.core.params import Config
from dc_servo_friction.core.reference import reference_at, trajectory_of
from dc_servo_friction.core.switch import switch_sample
from dc_servo_friction.core.timing import stamp_ns
from dc_servo_friction.nodes.follower import FollowerNode, shed_backlog
from dc_servo_friction.nodes.livesets import CheckSpec
from dc_servo_friction.nodes.messages import joint_state
from dc_servo_friction.nodes.offloop import Job, off_loop, plan_check, warm_up
from dc_servo_friction.nodes.process import run_node


def noload_at(config: Config, k: int) -> NoLoadLoop:
    """The no-load loop of ``config`` after samples 0..k-1, ready to compute sample k (a live change, off the loop).

    The model's samples from a change on are those of a no-load loop that ran with the new values from
    sample 0 (module docstring); run here, that replay costs the loop nothing however long the run is.
    """
    loop = NoLoadLoop(config, gain_for(config).kp)
    traj = trajectory_of(config)
    for j in range(k):
        loop.step(reference_at(traj, j)[0])
    return loop


def check_change(config: Config, base: Config | None, running: bool, lockstep: bool) -> tuple[bool, bool]:
    """A runtime change must also give a valid gain schedule (as the controller checks it: nodes.controller).

    Returns:
        (it takes the long lead, it is prepared off the loop): where it is (nodes.offloop.plan_check),
        the work starts in :meth:`ModelNode.apply_config`, which knows the change's sample.
    """
    lead, off = plan_check(config, base, running=running, lockstep=lockstep)
    if not off:
        gain_for(config)
    return lead, off


class ModelNode(FollowerNode):
    """NoLoadLoop publishing model/state and model/command one or more samples ahead of the drive."""

    def __init__(self) -> None:
        """Build the no-load loop from the parameters and create the topics."""
        super().__init__("model")
        self.pub_state = self.data_publisher(JointState, "model/state")
        self.pub_cmd = self.data_publisher(JointState, "model/command")
        self._state_msg = joint_state()
        self._cmd_msg = joint_state()
        self.lead = self.timing.model_lead
        #: A change, the sample it applies from (core.switch), whether it takes the long lead, and its no-load
        #: loop prepared off the loop at that sample (nodes.offloop; None: built here), until that sample.
        self._staged: tuple[Config, int, bool, Job[NoLoadLoop] | None] | None = None
        #: The change check_values accepted last: (config, it takes the long lead, it is prepared off the loop).
        self._checked: tuple[Config, bool, bool] | None = None
        self._lead_due = False  # real time: 0..lead still to publish once the epoch is known

    def build(self, config: Config) -> None:
        """The no-load loop of ``config`` at sample 0."""
        super().build(config)
        self.loop_model = NoLoadLoop(config, gain_for(config).kp)
        self.loop_config = config
        self.next = 0  # next model sample to compute
        self.publish_floor = -1  # first sample to publish (set by the first drive sample)
        if not self.defers_sets():  # built here, not by the worker: its caches learn this loop
            warm_up(config)

    def check_spec(self) -> CheckSpec:
        """:func:`check_change` from the staged (else the running) loop."""
        base = self._staged[0] if self._staged is not None else self.loop_config
        return check_change, (base, self.last_k >= 0, self.timing.lockstep)

    def keep_check(self, config: Config, kept: tuple[bool, bool]) -> None:
        """Keep (long lead, prepared off the loop) for :meth:`apply_config`, which starts the work off the loop."""
        self._checked = (config, *kept)

    def apply_config(self, config: Config) -> None:
        """The no-load loop with the new values from the change's sample on (see the module docstring).

        A change of the controller's (nodes.owner) applies from the sample the controller applies it
        from (core.switch): samples published ahead from there on are published again; a later one
        waits for :meth:`_advance`. Any other change applies from the next sample not yet published.
        """
        accepted = self._checked
        checked, off = accepted[1:] if accepted is not None and accepted[0] == config else (False, False)
        self._checked = None
        upto = self.next
        stamp = self.owner_follow.change_stamp_ns if self.owner_follow is not None else None
        if stamp is None or self.epoch_ns is None or self.last_k < 0:
            k = upto
        else:
            k = switch_sample(stamp - self.epoch_ns, self.last_k, self.dt_s, checked=checked)
        # Off the loop: the no-load loop of the new values, run through samples 0..k-1 there.
        job = off_loop(noload_at, config, k) if off else None
        self._staged = (config, k, checked, job)
        self.note_later(f"no-load loop with the new values from sample {k}")
        self._advance(upto - 1)

    def read_ahead(self) -> None:
        """The staged change's no-load loop is read (unpickled) at a slot, not at the switch."""
        if self._staged is not None and self._staged[3] is not None:
            self._staged[3].done()

    def _switch(self) -> None:
        """Replay the no-load loop from sample 0 with the staged values; publish from their sample on."""
        assert self._staged is not None
        config, k, _, job = self._staged
        self._staged = None
        prepared = None
        if job is not None:
            try:
                prepared = job.result()
            except Exception as exc:  # refused or failed off the loop: the loop must run on, as a set refused
                self.get_logger().error(f"the change cannot be applied, the no-load loop runs on: {exc}")
                return
        if k < self.next:
            self.count("republished_after_change", self.next - k)
        floor = max(self.publish_floor, k)
        if prepared is None:
            self.build(config)  # _advance replays samples 0..k-1 unpublished
        else:
            FollowerNode.build(self, config)
            self.loop_model, self.loop_config, self.next = prepared, config, k
        self.publish_floor = floor

    def _advance(self, target: int) -> None:
        """Compute model samples up to ``target``; publish those >= ``self.publish_floor``.

        In real time at most ``lead + follower_max_lag`` samples below ``target`` are published: an
        overloaded model computes the older ones unpublished and counts them (``skipped_samples``).
        """
        staged = self._staged
        # A change whose check is not done by its sample applies once it is (the samples from its sample
        # on, published with the old values meanwhile, are published again).
        if staged is not None and target >= staged[1] and (staged[3] is None or staged[3].done()):
            self._advance(staged[1] - 1)  # the old values up to the change (nothing if published already)
            self._switch()
        first = max(self.next, self.publish_floor)
        self.publish_floor = max(self.publish_floor, shed_backlog(self, first, target - self.lead, self.max_lag))
        publish_from = self.publish_floor
        loop, traj, dt = self.loop_model, self.traj, self.dt_s
        while self.next <= target:
            j = self.next
            step = loop.step(reference_at(traj, j)[0])
            self.next = j + 1
            if j < publish_from:
                continue
            s = step.state
            stamp = stamp_ns(j, dt)
            m = self._state_msg
            self.put_stamp(m, stamp)
            m.position, m.velocity, m.effort = [s.theta], [s.omega], [s.current]
            self.pub_state.publish(m)
            c = self._cmd_msg
            self.put_stamp(c, stamp)
            c.effort = [step.voltage]
            self.pub_cmd.publish(c)
            self.samples += 1

    # ---- FollowerNode hooks -------------------------------------------------------------------
    def publish_upto(self, k: int) -> None:
        """Model samples up to k + lead."""
        self._advance(k + self.lead)

    def waiting_for(self) -> list[str]:
        """In model_following also the controller: a model/state subscriber, and its loop parameters."""
        follow = self.owner_follow
        if follow is not None:
            follow.poll()
        what = self.start_conditions()
        if self.config.compensation.mode == "model_following":
            if self.pub_state.get_subscription_count() < 1:
                what.append("the controller (a model/state subscriber)")
            elif follow is not None and not follow.synced:
                what.append(f"the loop parameters of {follow.owner}")
        return what

    def after_spin(self, now_ns: int) -> bool:
        """Take the controller's start values once it is up (whenever it starts)."""
        if self.owner_follow is not None:
            self.owner_follow.poll()
        return False

    def joined(self, k: int) -> None:
        """Joined a running drive: real time replays 0..k-1 unpublished and publishes from k on.

        Lock-step publishes from sample 0 whatever the first drive sample: a follower's keep-last-1
        reader may have skipped the drive's sample 0, and a lock-step run starts at sample 0.
        """
        if k >= self.next and not self.timing.lockstep:
            self.publish_floor = k

    def restart(self, k: int) -> str:
        """The no-load loop from sample 0, published from k on."""
        if self._staged is not None:  # its sample was the old run's
            self._switch()
        self.loop_model.reset()
        self.next = 0
        self.publish_floor = k
        return "no-load loop reset"

    def started(self) -> None:
        """A run starts at sample 0: in real time publish 0..lead before the drive's first sample.

        That is as soon as the drive's epoch is known (its stamps need it), which the drive latches
        before its sample 0. In lock-step they wait for the drive's sample 0 (the controller waits
        for them there): the drive starts only once every peer is up, so the recorder, whenever it
        was started, gets them.
        """
        self.publish_floor = 0
        self._lead_due = not self.timing.lockstep
        self.on_epoch()

    def on_epoch(self) -> None:
        """Real time: publish the first samples once the epoch is known (see :meth:`started`)."""
        if self._lead_due and self.epoch_ns is not None:
            self._lead_due = False
            self._advance(self.lead)

    def extra_values(self) -> dict[str, str]:
        """Progress for diagnostics."""
        return {"sample": str(self.last_k), "model_ahead_to": str(self.next - 1), "lead": str(self.lead)}


def main(argv: list[str] | None = None) -> int:
    """Entry point of `ros2 run dc_servo_friction model`."""
    return run_node("model", ModelNode, argv)


if __name__ == "__main__":
    sys.exit(main())

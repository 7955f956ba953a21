"""Bags: the single record of an experiment (rosbag2 version 9, MCAP or sqlite3; no rclpy).

:mod:`.writer` writes the offline engine's :class:`~dc_servo_friction.core.engine.RunResult` in
exactly the layout the ROS recorder (:mod:`.recording`) writes; :func:`.align.read_bag` reads either
back into aligned arrays named like :data:`dc_servo_friction.core.engine.SIGNALS`.

Modules, each importing only those listed before it (the package is acyclic):

* :mod:`.errors`: :class:`~.errors.BagError`;
* :mod:`.records`: raw record types (topic summaries, messages before alignment, diagnostics);
* :mod:`.metadata`: ``custom_data`` (run context, git revision) and its sidecar copy;
* :mod:`.codec`: CDR of the contract's fixed-shape messages;
* :mod:`.storage_mcap`, :mod:`.storage_sqlite3`: readers of one storage file, also cut-off ones;
* :mod:`.reader`: finds the bag of a path (:func:`~.reader.resolve_bag`) and reads its messages;
* :mod:`.run_data`: :class:`~.run_data.RunData`, a bag aligned by stamp;
* :mod:`.align`: raw messages to :class:`~.run_data.RunData` (:func:`~.align.read_bag`);
* :mod:`.writer`, :mod:`.recording`: bag writers (offline runs; the recorder's writer thread).

Layout (topic names as in :mod:`dc_servo_friction.contract`, absolute in the bag, optionally under
a namespace such as ``/axis1``). Every JointState names one joint, ``motor``, and its
``header.stamp`` is epoch + t_k, t_k the time of the sample it belongs to (the contract):

=========================== ============================================================
topic                       fields
=========================== ============================================================
``reference``               position = theta_ref [rad], velocity = omega_ref [rad/s]
``drive/state``             position = theta [rad], velocity = omega [rad/s], effort = i_A [A]
``drive/command``           effort = u_A [V] (the sample it answers)
``drive/friction``          effort = F [N*m], mean over the period from the stamp
``model/state``             position = theta_0 [rad], velocity = omega_0 [rad/s], effort = i_A0 [A]
``model/command``           effort = u_A0 [V]
``controller/compensation`` effort = u_comp [V], position = tracking error [rad]
``diagnostics``             DiagnosticArray, key/value pairs per node (ROS runs only)
``clock``                   rosgraph_msgs/Clock = t_k (offline and lock-step runs)
``drive/epoch``             builtin_interfaces/Time: the stamp of sample 0 (ROS runs)
=========================== ============================================================

Stamps are integer nanoseconds, epoch + t_k with t_k = round(k * dt * 1e9)
(:func:`dc_servo_friction.core.timing.stamp_ns`, the rule the drive node stamps with), so sample times
round-trip exactly. The epoch is 0 in offline and lock-step runs and the ROS time of sample 0 in
real-time runs; the analysis counts time from it (:func:`.align.read_bag`). In an offline bag the log
time of each message equals its stamp; in a recorder bag it is the receive time on the recorder's ROS
clock (simulation time in lock-step), so log times and stamps share one time base. Bags name
``ros_distro: jazzy`` and, in MCAP, the sender's stamp as publish time (:mod:`.jazzy`).

The bag metadata ``custom_data`` (string values; JSON where structured) holds what is needed to
reproduce the run; the same dict is also written at the start of the recording to
``custom_data.json`` in the bag directory, so a recording killed before its metadata was written
still knows its configuration:

* ``format``: ``dc_servo_friction/1``;
* ``writer``: ``simulate`` (offline engine) or ``recorder`` (ROS recorder node);
* ``config``: JSON object of every parameter, dotted keys (:meth:`Config.to_values`);
* ``package_version``, ``git_revision`` (``unknown`` outside a git checkout);
* ``timing_mode``: ``offline``, ``lockstep`` or ``realtime``;
* ``compensation_mode``, ``reference`` (JSON of the reference.* group);
* ``gain``: JSON of the Kp decision (kp, requested, limit [V/rad], clamped, margins);
* ``start_time``: wall-clock start, ISO 8601 UTC;
* ``period_ns``: sample period dt [ns] (a float: 1/3 ms is no whole number of ns);
* ``stamp_origin_ns``: stamp of sample 0 [ns] (0);
* ``node_parameters``: JSON ``{node: {parameter: value}}`` (recorder, when known).

MCAP is the default storage: the rosbags sqlite3 writer commits only in ``close()``, so a crash
loses the whole run unless the writer is flushed (:func:`.writer.flush_writer`, which the recorder calls
periodically). Errors are :class:`~.errors.BagError` with a one-line message naming the path.
"""

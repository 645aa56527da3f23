"""``observer`` node: u, y, θ in; x_hat, residual, f_hat, fault_state and /diagnostics out.

    ros2 run apo_ros observer --ros-args --params-file config/circuit_apo.yaml [-r __ns:=/plant1]

The gains come from the parameters (a gains file written by ``design``, or ``-p gains_file:=``);
they are validated at start-up and a bad one ends the process with exit code 2 and the
parameter's name. The node's own parameters: the table OBSERVER_PARAMS in apo_ros/ros/params.py
(``observer --help``, config/observer_node.yaml, docs/nodes.md).

With ``-p lifecycle:=true`` the observer is a managed node (rclpy.lifecycle): configure loads
and validates the gains (a bad file leaves it unconfigured, the reason in the log and on
/diagnostics), activate starts estimating and publishing (the estimator restarts from the next
sample), deactivate stops both, cleanup drops the gains, shutdown ends the process.

Running: ``detection.*``, the pairing and diagnostics settings change live (set_parameters),
from the next sample; ``gains_file`` swaps the gains at a sample boundary after validating them
and checking they fit the same topics; everything else that defines the observer is refused
with a reason. ``~/reset`` (std_srvs/Trigger) restarts the estimator. Every message is handled
inside the pipeline's guard: a bad message is rejected and reported, never fatal. Health timers
run on the steady clock, so STALE is reported under use_sim_time too.
"""
from __future__ import annotations

import sys
import threading

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import ExternalShutdownException
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ..core.pipeline import ERROR, FAULT_STATE, LEVEL_NAMES, OK, TOPICS, EstimatorPipeline, PipelineSettings, status_name
from ..core.reporting import StatusLimiter
from ..errors import ApoError, GainsError, ParameterError, error_line, quote
from ..io.cdr import FaultStateEncoder, JointStateEncoder, decode_joint_state, joint_state_max_bytes
from ..io.gains import DETECTION_KEYS, detection_with, gains_fit, gains_from_flat, load_gains
from .messages import (DIAGNOSTICS_QOS, SOURCE_MAX_BYTES, VectorPublisher, checked_depth, message_class, ns_to_stamp,
                       source_qos, use_profiles, vector_qos)
from .params import OBSERVER_PARAMS, help_text, parameter_descriptor, wants_help
from .spinning import guarded, interrupt, run_node, spin_events
from .take import Receiver

NODE_PARAMS = {p.name for p in OBSERVER_PARAMS} | {"use_sim_time"}  # not part of the gains
LIVE_NODE_PARAMS = {p.name for p in OBSERVER_PARAMS if p.live}
INACTIVE = "inactive: not estimating (ros2 lifecycle set <node> activate)"  # the managed node's status


def _full_name(namespace: str, name: str) -> str:
    return f"{namespace.rstrip('/')}/{name}"


def _plain(p: Parameter):
    """A parameter's value as plain Python (arrays as lists)."""
    v = p.value
    if p.type_ in (Parameter.Type.DOUBLE_ARRAY, Parameter.Type.INTEGER_ARRAY, Parameter.Type.STRING_ARRAY,
                   Parameter.Type.BOOL_ARRAY, Parameter.Type.BYTE_ARRAY):
        v = list(v)
    return v


class _Observer:
    """The observer's behaviour, on a plain node (``ObserverNode``) or a managed one
    (``ManagedObserverNode``): ``_configure`` builds everything from the parameters,
    ``_teardown`` removes it."""

    def _init_common(self) -> None:
        self.pipeline: EstimatorPipeline | None = None
        self.gains_file = None
        self.active = False
        self.done = False  # the managed node was shut down: the process ends
        self.options = {p.name: self._param(p.name, p.default) for p in OBSERVER_PARAMS}
        self.status_name = status_name(self.get_namespace())
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        self._pubs: list = []  # what _configure made and _teardown removes
        self._subs: list = []
        self._timers: list = []
        self._receiver = None  # a sources file's subscriptions, drained in a thread (take.Receiver)
        self._lock = threading.RLock()  # what that thread and the executor's callbacks share: the pipeline
        self._last_reported = None
        self.limiter = StatusLimiter(self.options["diagnostics.period"])
        self._graph_text = ""  # the last conflict on our output topics that was logged
        self.create_service(Trigger, "~/reset", self._on_reset)
        self._describe_parameters()
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def _describe_parameters(self) -> None:
        """Every parameter's descriptor from the tables (apo_ros/ros/params.py: meaning, unit, range,
        read-only; ``ros2 param describe``); dynamically typed, since our own callback checks every
        value's type, so that a refusal names the parameter. A value outside its range keeps the
        descriptor without the range: the checks at configure refuse it, naming it."""
        for name, param in self.get_parameters_by_prefix("").items():
            if name == "use_sim_time" or self.describe_parameter(name).read_only:
                continue
            descriptor = parameter_descriptor("observer", name, param.type_.value)
            try:
                self.set_descriptor(name, descriptor)
            except InvalidParameterValueException:
                descriptor.floating_point_range, descriptor.integer_range = [], []
                self.set_descriptor(name, descriptor)

    def set_parameters_atomically(self, parameter_list: list[Parameter]) -> SetParametersResult:
        """What rclpy's parameter services call for ``ros2 param set`` and ``ros2 param load``: a
        value equal to the one the parameter has is accepted without a change (a ``param dump``, or
        the gains file the node runs, loads back without a refusal), a read-only one that would
        change is refused with the reason (rclpy's own refusal does not say why)."""
        changed = [p for p in parameter_list if not self._unchanged(p)]
        if not changed:
            return SetParametersResult(successful=True)
        for p in changed:
            if self.has_parameter(p.name) and self.describe_parameter(p.name).read_only:
                return SetParametersResult(successful=False, reason=error_line(self._refusal(p.name)))
        return super().set_parameters_atomically(changed)

    def _unchanged(self, p: Parameter) -> bool:
        if not self.has_parameter(p.name):
            return False
        current = self.get_parameter(p.name)
        return current.type_ == p.type_ and _plain(current) == _plain(p)

    @staticmethod
    def _refusal(name: str) -> ParameterError:
        """Why a parameter that is not live cannot change on a running node."""
        if name in NODE_PARAMS:
            return ParameterError("cannot change on a running node (restart it)", f"parameter '{name}'")
        return ParameterError("defines the observer and cannot change on a running node; load other "
                              "gains with the gains_file parameter", f"parameter '{name}'")

    def _param(self, name: str, default):
        if not self.has_parameter(name):
            self.declare_parameter(name, default)
        value = self.get_parameter(name).value
        if type(value) is not type(default):
            raise ParameterError(f"must be {type(default).__name__}, got {quote(value)}", f"parameter '{name}'")
        return value

    # -- building ---------------------------------------------------------------------------------
    def _load_gains(self):
        path = self.options["gains_file"]
        if path:
            return load_gains(path)
        flat = {name: _plain(p) for name, p in self.get_parameters_by_prefix("").items()
                if name not in NODE_PARAMS and p.type_ != Parameter.Type.NOT_SET}
        return gains_from_flat(flat)

    def _configure(self) -> None:
        """Load and validate the gains, build the pipeline, publishers, subscriptions, timer.
        Raises ApoError (nothing is left half-built)."""
        o = self.options
        if isinstance(o["messages.max_bytes"], bool) or o["messages.max_bytes"] < 0:
            raise ParameterError(f"must be >= 0, got {quote(o['messages.max_bytes'])}", "parameter 'messages.max_bytes'")
        if not o["graph.check_period"] > 0:
            raise ParameterError(f"must be > 0, got {quote(o['graph.check_period'])}", "parameter 'graph.check_period'")
        qos = vector_qos(checked_depth(o["qos.depth"]))
        gf = self._load_gains()
        g = gf.gains
        settings = PipelineSettings(max_pending=o["pairing.max_pending"], event_hold=o["diagnostics.hold"],
                                    stale_after=o["stale_after"])
        sm, readers, classes = self._load_sources(g)
        self.pipeline = EstimatorPipeline(g, gf.detection, gf.runtime.discretization, gf.runtime.reset_after, settings,
                                          verified_rate=gf.runtime.verified_rate, min_rate=gf.runtime.min_rate,
                                          sources=sm)
        self.gains_file = gf
        self.max_bytes = {t: o["messages.max_bytes"] or joint_state_max_bytes(self.pipeline.checker.labels[t])
                          for t in TOPICS}
        out = self.pipeline.output_labels
        self.pub_x = VectorPublisher(self, "x_hat", out["x_hat"], qos)
        self.pub_r = VectorPublisher(self, "residual", out["residual"], qos)
        self.pub_f = VectorPublisher(self, "f_hat", out["f_hat"], qos)
        self.pub_state = self.create_publisher(JointState, FAULT_STATE, qos)
        self._pubs = [self.pub_x.pub, self.pub_r.pub, self.pub_f.pub, self.pub_state]
        self._set_state_encoder()
        if sm is None:
            self._subs = [self.create_subscription(JointState, topic, self._callback(topic), qos, raw=True)
                          for topic in ("u", "y", "theta")]
        else:
            sq = source_qos(checked_depth(o["qos.depth"]), o["sources.reliability"])
            self._receiver = Receiver(self, classes, sq, self._source_handler(readers), self._lock)
        self._start_timer()
        self.hardware_id = gf.model.name or str(gf.provenance.get("model_name", "plant"))
        kind = g.kind.upper()
        det = "thresholds " + ", ".join(f"{t:.4g}" for t in gf.detection.threshold) if gf.detection else "no thresholds"
        self.get_logger().info(f"{kind} observer ready: n={g.n} m={g.m} p={g.p} p_f={g.pf} h={g.h}, "
                               f"{gf.runtime.discretization} discretisation, {det}; designed for model "
                               f"'{gf.model.name or '?'}' (digest {gf.model.digest[:12] or 'not recorded'})")

    def _load_sources(self, g):
        """The sources file (parameter ``sources_file``), checked against the gains' labels and the
        installed message types: (SourceMap, readers, message classes) or (None, None, None)."""
        path = self.options["sources_file"]
        if not path:
            return None, None, None
        from ..io.sources import installed_definition, load_sources, topic_readers

        lab = g.labels
        sm = load_sources(path, {"inputs": lab["inputs"], "outputs": lab["outputs"], "parameters": lab["parameters"]})
        readers = topic_readers(sm, lambda topic, t: installed_definition(t))
        classes = {t: message_class(p.type, f"{path}: signals.{p.signals[0].label}") for t, p in sm.topics.items()}
        return sm, readers, classes

    def _set_state_encoder(self) -> None:
        """fault_state carries the evaluator: only with detection settings."""
        det = self.pipeline.detection
        labels = self.pipeline.output_labels["f_hat"]
        self.state_encoder = FaultStateEncoder(labels, det.threshold) if det is not None else None

    def _start_timer(self) -> None:
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.diag_timer = self.create_timer(self.options["diagnostics.period"],
                                            guarded(self.context, lambda: self.publish_diagnostics(force=True)),
                                            clock=steady)
        self.graph_timer = self.create_timer(self.options["graph.check_period"],
                                             guarded(self.context, self.check_graph), clock=steady)
        self._timers = [self.diag_timer, self.graph_timer]

    def _close_receiver(self) -> None:
        if self._receiver is not None:
            self._receiver.close()  # not under the lock: the thread may be waiting for it
            self._receiver = None

    def destroy_node(self):
        self._close_receiver()  # the thread ends before the node and its context go
        return super().destroy_node()

    def _teardown(self) -> None:
        self._close_receiver()
        if self.pipeline is not None and self.pipeline.counters.samples:
            self.get_logger().info(f"observer summary: {self.pipeline.summary()}")
        for t in self._timers:
            self.destroy_timer(t)
        for s in self._subs:
            self.destroy_subscription(s)
        for p in self._pubs:
            self.destroy_publisher(p)
        self._pubs, self._subs, self._timers = [], [], []
        interrupt(self)
        self.pipeline = None
        self.gains_file = None
        self.active = False

    # -- the per-sample path --------------------------------------------------------------------
    def _callback(self, topic: str):
        pipeline = self.pipeline
        labels = pipeline.checker.labels[topic]
        layout = JointStateEncoder(labels, len(labels))  # the layout the plant sends: decoded in place
        context = self.context
        limit = self.max_bytes[topic]

        def cb(data: bytes) -> None:
            if not self.active:
                return
            try:
                if len(data) > limit:  # the earliest rclpy lets us look: before any copy or decode
                    pipeline.too_large(topic, len(data), limit)
                    del data
                    self.publish_diagnostics()
                    return
                try:
                    fast = layout.decode(data)
                    if fast is not None:
                        stamp, values = fast
                        names = ()  # the labels were the expected ones, byte for byte
                    else:
                        stamp, values, names = decode_joint_state(data)
                except Exception as exc:  # a message we cannot even read
                    pipeline.reject(topic, f"unreadable message ({exc})")
                    self.publish_diagnostics()
                    return
                self._publish_step(pipeline, pipeline.push(topic, stamp, values, names))
            except (KeyboardInterrupt, ExternalShutdownException):
                return  # SIGINT raised in this callback after rclpy shut the context down
            except Exception:
                if rclpy.ok(context=context):
                    raise
                # SIGINT/SIGTERM shut the context down while we published: that is a shutdown
        return cb

    def _publish_step(self, pipeline, step) -> None:
        """The samples a message completed (the estimate first: it is what users wait for), the flag
        changes into the log, /diagnostics when due."""
        enc = self.state_encoder
        for out in step.outputs:
            self.pub_f.publish(out.stamp_ns, out.f_hat)
            self.pub_r.publish(out.stamp_ns, out.r)
            self.pub_x.publish(out.stamp_ns, out.x_hat)
            if enc is not None:
                self.pub_state.publish(enc.encode(out.stamp_ns, out.eps, out.flags))
        if step.report:
            if pipeline.flag_changes:
                for text in pipeline.flag_changes:
                    self.get_logger().info(text)
                pipeline.flag_changes.clear()
            self.publish_diagnostics()

    def _source_handler(self, readers: dict):
        """A sources file's message (take.Receiver, in its thread, under the lock): its numbers
        read by field path (io/fields.py), timed by its header stamp or, without one, by the
        middleware's receive timestamp (by the node's clock on sim time)."""
        pipeline = self.pipeline
        context = self.context
        limit = self.options["messages.max_bytes"] or SOURCE_MAX_BYTES
        clock = self.get_clock()

        def handle(topic: str, data: bytes, received_ns: int) -> None:
            if not self.active:
                return
            try:
                if len(data) > limit:
                    pipeline.too_large(topic, len(data), limit)
                    del data
                    self.publish_diagnostics()
                    return
                try:
                    stamp, values = readers[topic].read(data)
                except Exception as exc:  # a too-short array, a missing name, bytes of another type
                    pipeline.reject(topic, f"unreadable message ({exc})")
                    self.publish_diagnostics()
                    return
                if stamp is None:
                    stamp = clock.now().nanoseconds if clock.ros_time_is_active else received_ns
                self._publish_step(pipeline, pipeline.push_source(topic, stamp, values))
            except (KeyboardInterrupt, ExternalShutdownException):
                return
            except Exception:
                if rclpy.ok(context=context):
                    raise
        return handle

    def publish_diagnostics(self, force: bool = False, level: int | None = None, message: str = "") -> None:
        """On every change of level or message, and periodically (force); ``level``/``message``
        publish a status of their own (e.g. a failed configure)."""
        with self._lock:
            self._publish_diagnostics(force, level, message)

    def _publish_diagnostics(self, force: bool, level: int | None, message: str) -> None:
        pipe = self.pipeline
        if level is None:
            if pipe is None:
                return
            # an inactive (managed) observer says so, at the period like any status
            level, message = pipe.health() if self.active else (OK, INACTIVE)
            key = (level, message if level != 3 else "stale")
            if not force and key == self._last_reported:
                return
            if not self.limiter.allow(level, force):
                return  # a repeated WARN/ERROR within diagnostics.period: counted, sent with the next status
            self._last_reported = key
        arr = DiagnosticArray()
        out = pipe.last_output if pipe is not None else None
        arr.header.stamp = ns_to_stamp(out.stamp_ns) if out is not None else self.get_clock().now().to_msg()
        st = DiagnosticStatus(level=bytes([level]), name=self.status_name, message=message,
                              hardware_id=getattr(self, "hardware_id", ""))
        if pipe is not None:
            kv = pipe.key_values() + [("active", "true" if self.active else "false"),
                                      ("gains_file", self.options["gains_file"] or "(parameters)"),
                                      ("repeated", str(self.limiter.repeated))]
            st.values = [KeyValue(key=k, value=v) for k, v in kv]
        arr.status = [st]
        self.diag_pub.publish(arr)
        if level >= 2 and not force:
            self.get_logger().warn(f"{LEVEL_NAMES[level]}: {message}", throttle_duration_sec=1.0)

    def check_graph(self) -> None:
        """One observer per namespace: ERROR naming every other node that publishes on one of
        our output topics (the graph API lists the publishers per topic; a second node of our
        own name shows as one publisher more than we made)."""
        with self._lock:
            self._check_graph()

    def _check_graph(self) -> None:
        pipe = self.pipeline
        if pipe is None:
            return
        rx = self._receiver
        if rx is not None and rx.error:
            text = f"the sources' receive thread stopped: {rx.error}"
            if pipe.conditions.get("sources") is None:
                self.get_logger().error(text)
            pipe.set_condition("sources", ERROR, text)
        me = (self.get_name(), self.get_namespace())
        found = []
        for pub in self._pubs:
            infos = self.get_publishers_info_by_topic(pub.topic_name)
            others = sorted({_full_name(i.node_namespace, i.node_name) for i in infos
                             if (i.node_name, i.node_namespace) != me})
            if sum((i.node_name, i.node_namespace) == me for i in infos) > 1:
                others.append(_full_name(me[1], me[0]) + " (another node of this name)")
            found += [f"{o} on {pub.topic_name}" for o in others]
        text = ""
        if found:
            text = ("another node publishes this observer's outputs: " + "; ".join(found[:6])
                    + " - run one observer per namespace (-r __ns:=/other)")
        pipe.set_condition("graph", ERROR if text else None, text)
        if text != self._graph_text:
            self._graph_text = text
            if text:
                self.get_logger().error(text)
            self.publish_diagnostics()

    # -- live changes -----------------------------------------------------------------------------
    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Validate every change first; apply them all or none."""
        try:
            apply = self._plan([(p.name, _plain(p)) for p in params])
        except ApoError as exc:
            return SetParametersResult(successful=False, reason=error_line(exc))
        with self._lock:
            for fn in apply:
                fn()
        if apply:
            self.publish_diagnostics(force=True)
        return SetParametersResult(successful=True)

    def _plan(self, changes: list[tuple[str, object]]) -> list:
        """The functions that apply ``changes``, or an ApoError naming the first bad one."""
        apply = []
        detection = {k: v for k, v in changes if k in DETECTION_KEYS}
        for name, value in changes:
            if name in DETECTION_KEYS or name == "use_sim_time":
                continue
            if name == "gains_file":
                apply.append(self._plan_gains(value))
            elif name in LIVE_NODE_PARAMS:
                apply.append(self._plan_option(name, value))
            else:
                raise self._refusal(name)
        if detection:
            if self.pipeline is None:
                raise ParameterError("the observer is not configured", "detection")
            try:
                new = detection_with(self.pipeline.detection, detection, self.pipeline.g.pf)
            except GainsError as exc:
                raise ParameterError(exc.message, exc.where) from None

            def set_detection():
                self.pipeline.set_detection(new)
                self._set_state_encoder()
                self.get_logger().info(f"detection settings changed: {', '.join(sorted(detection))}")
            apply.append(set_detection)
        return apply

    def _plan_option(self, name: str, value):
        spec = next(p for p in OBSERVER_PARAMS if p.name == name)
        if isinstance(value, bool) or not isinstance(value, spec.type) or not value > 0:
            raise ParameterError(f"must be a positive {spec.type_name}, got {quote(value)}", f"parameter '{name}'")

        def set_option():
            self.options[name] = value
            if self.pipeline is not None:
                s = self.pipeline.s
                self.pipeline.s = PipelineSettings(
                    max_pending=self.options["pairing.max_pending"], event_hold=self.options["diagnostics.hold"],
                    stale_after=self.options["stale_after"], gap_factor=s.gap_factor)
                self.limiter.period = self.options["diagnostics.period"]
                if name == "diagnostics.period":
                    for t in self._timers:
                        self.destroy_timer(t)
                    self._start_timer()
                    interrupt(self)
        return set_option

    def _plan_gains(self, path):
        if not isinstance(path, str) or not path:
            raise ParameterError("must name a gains file", "parameter 'gains_file'")
        new = load_gains(path)  # validated as at start-up: GainsError names the file and parameter
        if self.gains_file is not None:
            why = gains_fit(new, self.gains_file)
            if why:
                raise GainsError("does not fit the running observer's topics: " + "; ".join(why), path)

        def swap():
            self.options["gains_file"] = path
            if self.pipeline is None:
                return  # an unconfigured managed node loads it at configure
            g = new.gains
            self.pipeline.swap_gains(g, new.detection, new.runtime.discretization, new.runtime.reset_after,
                                     new.runtime.verified_rate, new.runtime.min_rate)
            self.gains_file = new
            self._set_state_encoder()
            self.get_logger().info(f"gains swapped: {path} (model '{new.model.name or '?'}')")
        return swap

    def _on_reset(self, request, response):
        if self.pipeline is None:
            response.success, response.message = False, "the observer is not configured"
            return response
        with self._lock:
            self.pipeline.restart("~/reset service")
        self.publish_diagnostics(force=True)
        response.success, response.message = True, "observer restarted: it estimates again from the next sample"
        return response


class ObserverNode(_Observer, Node):
    """The plain observer: configured and active from the start."""

    def __init__(self, **kw):
        Node.__init__(self, "observer", automatically_declare_parameters_from_overrides=True, **kw)
        self._init_common()
        self._configure()
        self.active = True
        self.publish_diagnostics(force=True)


class ManagedObserverNode(_Observer, LifecycleNode):
    """The observer as a managed (lifecycle) node (``-p lifecycle:=true``)."""

    def __init__(self, **kw):
        LifecycleNode.__init__(self, "observer", automatically_declare_parameters_from_overrides=True, **kw)
        self._init_common()
        self.get_logger().info("managed observer: unconfigured (configure loads the gains)")

    def on_configure(self, state) -> TransitionCallbackReturn:
        try:
            self._configure()
        except ApoError as exc:
            self._teardown()
            text = f"configure failed: {error_line(exc)}"
            self.get_logger().error(text)
            self.publish_diagnostics(level=2, message=text)
            return TransitionCallbackReturn.FAILURE
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state) -> TransitionCallbackReturn:
        with self._lock:
            self.pipeline.restart("activated")
            self.active = True
        self.get_logger().info("active: estimating and publishing")
        self.publish_diagnostics(force=True)
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state) -> TransitionCallbackReturn:
        self.active = False
        self.get_logger().info("inactive: not estimating, not publishing")
        self.publish_diagnostics(force=True)
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state) -> TransitionCallbackReturn:
        self._teardown()
        self.get_logger().info("cleaned up: the gains are dropped")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state) -> TransitionCallbackReturn:
        self._teardown()
        self.done = True
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS


def make_observer(**kw) -> Node:
    """The plain or the managed observer, as the ``lifecycle`` parameter says."""
    probe = Node("observer", automatically_declare_parameters_from_overrides=True, **kw)
    try:
        lifecycle = probe.get_parameter("lifecycle").value if probe.has_parameter("lifecycle") else False
    finally:
        probe.destroy_node()
    if not isinstance(lifecycle, bool):
        raise ParameterError(f"must be a bool, got {quote(lifecycle)}", "parameter 'lifecycle'")
    return ManagedObserverNode(**kw) if lifecycle else ObserverNode(**kw)


def _run(node) -> int:
    executor = node.options["executor"]
    if executor not in ("single", "events"):
        raise ParameterError(f"must be 'single' or 'events', got {quote(executor)}", "parameter 'executor'")
    spin_events(node, lambda: not node.done, executor=executor)
    return 0


def bounded_memory() -> None:
    """Before ROS starts: input samples in memory allocated per sample and freed when taken,
    writers with a 100 ms heartbeat (config/fastdds_observer.xml, unless
    FASTRTPS_DEFAULT_PROFILES_FILE names another profile file: ``messages.use_profiles``), and
    large allocations always mapped, so that what a burst of large messages took is given back
    to the system (glibc's mmap threshold fixed at 1 MiB instead of growing to the largest block
    freed)."""
    import ctypes

    use_profiles("fastdds_observer.xml", qos_from_xml=True)  # keep the XML's memory policy
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 1 << 20)  # M_MMAP_THRESHOLD
        libc.mallopt(-1, 1 << 20)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):
        pass


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    if wants_help(argv):
        print(help_text("observer"))
        return 0
    bounded_memory()
    return run_node(argv, make_observer, _run, finish=_summary)


def _summary(node) -> None:
    """At exit, the run in one line (cleanup logs it too: this one covers SIGINT/SIGTERM)."""
    pipe = getattr(node, "pipeline", None)
    if pipe is not None and pipe.counters.samples:
        try:
            node.get_logger().info(f"observer summary: {pipe.summary()}")
        except Exception:  # the logger is gone with the context: say it on stderr
            print(f"observer summary: {pipe.summary()}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())

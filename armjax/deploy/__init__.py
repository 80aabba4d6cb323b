"""Deployment: what takes a trained policy off the trainer and onto a robot.

    python -m armjax deploy export runs/foo                  # policy.onnx and policy.npz, checked against JAX
    python -m armjax deploy run runs/foo --robot sim         # the robot-side loop on a simulated arm
    python -m armjax deploy adapt runs/foo --mismatch mass_scale=1.3,latency=2
    python -m armjax deploy safety runs/foo --min-clearance 0 0.01   # held-out scenes, checker off / on

One module per part: `export` (the policy as one op list, written as ONNX
and as NumPy, checked against JAX), `numpy_policy` (that op list's NumPy
interpreter and the robot side's runtimes; NumPy and the stdlib only),
`robot` (the driver protocol, the simulated arm, a log replayer), `remote`
(the simulated arm in a process of its own, on its own clock), `shaping`
(policy targets to servo setpoints), `observe` (the task's observation,
commands and outcome in NumPy), `controller` (read → observe → infer → check
→ shape → command, with its fault handling), `rehearse` (all of it built
from a run and played on held-out scenes), `adapt` (identify a mismatched
arm and fine-tune for it). The safety checker's rules are `armjax.safety`,
a lower layer the compiled evaluation shares.
"""

from armjax.deploy.export import (EXPORTABLE_SPACES, Check, export_numpy, export_onnx, exported_success, onnx_gap,
                                  onnx_model, policy_program, verify)
from armjax.deploy.numpy_policy import NumpyPolicy, OnnxPolicy, load_policy
from armjax.deploy.remote import ProcessRobot
from armjax.deploy.robot import JointState, LogReplayer, Mismatch, RobotFault, RobotInterface, SimRobot, Trace
from armjax.deploy.shaping import ExponentialFilter, NoShaping, RuckigShaper, ShapingConfig, make_shaper

__all__ = ["EXPORTABLE_SPACES", "export_onnx", "onnx_gap", "onnx_model",
           "Check", "NumpyPolicy", "OnnxPolicy", "export_numpy", "exported_success", "load_policy", "policy_program",
           "verify",
           "JointState", "LogReplayer", "Mismatch", "ProcessRobot", "RobotFault", "RobotInterface", "SimRobot", "Trace",
           "ExponentialFilter", "NoShaping", "RuckigShaper", "ShapingConfig", "make_shaper"]

"""Deployment: what takes a trained policy off the trainer and onto a robot.

    python -m armjax deploy export runs/foo -o policy.onnx   # writes and verifies the graph
    python -m armjax deploy safety runs/foo --min-clearance 0 0.01   # held-out scenes, filter off / on

One module per part: `export` (ONNX graphs).
"""

from armjax.deploy.export import EXPORTABLE_SPACES, export_onnx, onnx_gap, onnx_model

__all__ = ["EXPORTABLE_SPACES", "export_onnx", "onnx_gap", "onnx_model"]

"""Command-line entry points, the top layer: nothing in armjax imports them.

    python -m armjax <command> [args]     # train, evaluate, scenes, deploy, mjcf, acm, plan, robot

Each command is a module here with a `main(argv) -> exit code`.
"""

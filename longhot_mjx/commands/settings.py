"""What a metrics.json records besides the results: the settings that change its records and the command.

Shared by `longhot evaluate`'s transport, object-nav and MultiON paths.
"""

from __future__ import annotations

import argparse
import shlex


def with_settings(doc: dict, args: argparse.Namespace, episodes, checkpoint: str | None, flat: bool) -> dict:
    """`doc` with ``settings`` (what else changes its records: the seed, a flat method's batch, and
    digests of the episodes and checkpoints) before its records, and the command line."""
    import hashlib
    import json

    from longhot_mjx.files import folder_digest

    listed = json.dumps([ep.to_dict() for ep in episodes], sort_keys=True, separators=(",", ":"))
    settings: dict = {"seed": args.seed}
    if flat:  # the batches and their keys (HTP's keys are per episode; its records do not depend on B)
        settings["batch"] = args.batch
    settings["episodes_sha256"] = hashlib.sha256(listed.encode()).hexdigest()
    paths = (
        ("checkpoint", checkpoint),
        ("closeness", getattr(args, "closeness", None)),
        ("exploration", getattr(args, "exploration", None)),
    )
    for name, path in paths:
        if path is not None:
            settings[f"{name}_sha256"] = folder_digest(path)
    records = doc.pop("records")
    return {**doc, "settings": settings, "records": records, "command": command_line(args)}


def command_line(args: argparse.Namespace) -> str:
    """The ``longhot ...`` command line that `args` came from (shell-quoted)."""
    return shlex.join(["longhot", *getattr(args, "_argv", [])])


def split_htp_settings(settings: list[str]) -> tuple[list[str], list[str]]:
    """``--set`` values split into the env config's and the HTP config's (``htp.KEY=VALUE``, returned
    without ``htp.``)."""
    env, htp = [], []
    for text in settings:
        key = str(text).partition("=")[0].strip()
        if key.startswith("htp."):
            htp.append(str(text).strip()[len("htp.") :])
        else:
            env.append(text)
    return env, htp

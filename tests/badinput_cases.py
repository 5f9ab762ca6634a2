"""The table of bad inputs for every `longhot` sub-command (run by tests/test_cli_bad_input.py and
tests/badinput.py). Each case must be refused with exit 2, one line naming the problem, nothing left behind.
"""

from __future__ import annotations

import copy
import gzip
import json
import os
import pickle
import shutil
import zlib
from collections.abc import Callable
from pathlib import Path

from badinput import TINY, Case, make_part

Setup = Callable[[Path, Path], None]
#: A YAML document that runs a shell command if loaded with an unsafe loader.
YAML_PAYLOAD = '!!python/object/apply:os.system ["touch PWNED"]'


class _Payload:
    def __reduce__(self):
        return (os.system, ("touch PWNED",))


#: A pickle that runs a shell command when unpickled.
PICKLE_PAYLOAD = pickle.dumps(_Payload())


# -- set-ups ------------------------------------------------------------------------------------


def both(*setups: Setup) -> Setup:
    def run(w: Path, s: Path) -> None:
        for f in setups:
            f(w, s)

    return run


def file(name: str, data: bytes | str = b"x\n", gz: bool = False) -> Setup:
    def run(w: Path, s: Path) -> None:
        p = w / name
        p.parent.mkdir(parents=True, exist_ok=True)
        raw = data.encode() if isinstance(data, str) else data
        p.write_bytes(gzip.compress(raw, mtime=0) if gz else raw)

    return run


def sparse(name: str, size: int) -> Setup:
    """A file of `size` bytes that takes no disk space (a hole)."""

    def run(w: Path, s: Path) -> None:
        with (w / name).open("wb") as f:
            f.truncate(size)

    return run


def folder(name: str) -> Setup:
    return lambda w, s: (w / name).mkdir(parents=True, exist_ok=True)


def gzip_bomb(name: str, inflated: int) -> Setup:
    def run(w: Path, s: Path) -> None:
        z = zlib.compressobj(9, zlib.DEFLATED, 16 + zlib.MAX_WBITS)
        block = b" " * 2**20
        with (w / name).open("wb") as f:
            f.write(z.compress(b'{"format": "longhot-episodes", "pad": "'))
            for _ in range(inflated // len(block)):
                f.write(z.compress(block))
            f.write(z.flush())

    return run


def _episodes_doc(s: Path) -> dict:
    return json.loads(gzip.decompress((s / "eps.json.gz").read_bytes()))


def dataset(edit: Callable[[dict], object], name: str = "e.json.gz", nan: str | None = None) -> Setup:
    """W/name: the sandbox's valid episode file with `edit(doc)` applied (and the string value `nan`
    written as a bare NaN, which JSON does not have)."""

    def run(w: Path, s: Path) -> None:
        doc = copy.deepcopy(_episodes_doc(s))
        edit(doc)
        text = json.dumps(doc)
        if nan is not None:
            text = text.replace(json.dumps(nan), "NaN")
        (w / name).write_bytes(gzip.compress(text.encode(), mtime=0))

    return run


def episode(field: str, value: object) -> Setup:
    return dataset(lambda d: d["episodes"][0].__setitem__(field, value))


def header(field: str, value: object) -> Setup:
    return dataset(lambda d: d.__setitem__(field, value))


def checkpoint(edit: Callable[[Path], object], src: str = "nomap", name: str = "ck") -> Setup:
    """W/name: a copy of the sandbox's checkpoint `src` with `edit(path)` applied."""

    def run(w: Path, s: Path) -> None:
        shutil.copytree(s / src, w / name)
        edit(w / name)

    return run


def json_edit(rel: str, edit: Callable[[dict], object]) -> Callable[[Path], None]:
    def run(folder: Path) -> None:
        doc = json.loads((folder / rel).read_text())
        edit(doc)
        (folder / rel).write_text(json.dumps(doc))

    return run


def write(rel: str, data: bytes | str) -> Callable[[Path], None]:
    def run(folder: Path) -> None:
        (folder / rel).write_bytes(data.encode() if isinstance(data, str) else data)

    return run


def garbage_params(folder: Path) -> None:
    for f in (folder / "params").rglob("*"):
        if f.is_file() and f.stat().st_size > 200:
            f.write_bytes(b"\0garbage")


def relabel(folder: Path) -> None:
    for rel in ("meta.json", "train_config.json"):
        json_edit(rel, lambda d: d.__setitem__("agent", "oraclemap_occ"))(folder)


def part(name: str, edit: Callable[[dict], object] | None = None, doc: dict | None = None) -> Setup:
    """W/name/metrics.json: the sandbox's part b (or `doc`) with `edit(doc)` applied."""

    def run(w: Path, s: Path) -> None:
        d = copy.deepcopy(doc) if doc is not None else json.loads((s / "b" / "metrics.json").read_text())
        if edit is not None:
            edit(d)
        (w / name).mkdir(parents=True, exist_ok=True)
        (w / name / "metrics.json").write_text(json.dumps(d))

    return run


def rec(field: str, value: object) -> Callable[[dict], None]:
    return lambda d: d["records"][0].__setitem__(field, value)


def deep(n: int = 200_000) -> str:
    return "[" * n + "]" * n


def run_folder(edit: Callable[[Path], object] | None = None) -> Setup:
    """W/run: a copy of the sandbox's tiny run folder with `edit(path)` applied."""

    def run(w: Path, s: Path) -> None:
        shutil.copytree(s / "run", w / "run")
        if edit is not None:
            edit(w / "run")

    return run


# -- command lines ------------------------------------------------------------------------------

GEN = ("generate", "--split", "test", "--level", "default", "--episodes", "1", "--no-progress")
SHOW = ("show", "--episode-file", "{W}/e.json.gz", "--out", "{W}/p")
SHOW_OK = ("show", "--episode-file", "{S}/eps.json.gz")
EV = ("evaluate", "--method", "scripted", "--episodes-file", "{S}/eps.json.gz", "--workers", "1")
EVO = (*EV, "--out", "{W}/o")
NOMAP = ("evaluate", "--method", "nomap", "--episodes-file", "{S}/eps.json.gz", "--workers", "1")
NOMAPO = (*NOMAP, "--out", "{W}/o", "--checkpoint")
MERGE = ("merge", "{S}/a")
EXP = ("export", "--checkpoint", "{S}/nomap", "--out")
# The tiny run's overrides first: code that wrongly accepts a case trains for seconds, not for hours.
TRAIN = ("train", "--config", "{S}/nomap.yaml", "--out", "{W}/r", *TINY)
DEMO = ("demo", "--episodes", "2", "--workers", "1")


def C(command: str, kind: str, argv, expect: str, setup: Setup | None = None) -> Case:  # noqa: N802
    return Case(command, kind, tuple(argv), expect, setup)


def _set(doc: dict, path: str, value: object) -> None:
    keys = path.split(".")
    for k in keys[:-1]:
        doc = doc[k]
    doc[keys[-1]] = value


CASES: list[Case] = [
    # -- the parser itself
    C("cli", "no sub-command", [], "required: command"),
    C("cli", "unknown sub-command", ["frobnicate"], "frobnicate"),
    C("cli", "unknown option", [*EVO, "--bogus"], "--bogus"),
    # -- generate: arguments
    *[
        C("generate", f"{flag} {value}", [*GEN, flag, value, "--out", "{W}/g"], flag)
        for flag, value in [
            ("--episodes", "0"),
            ("--episodes", "-3"),
            ("--episodes", "abc"),
            ("--objects", "0"),
            ("--objects", "9"),
            ("--seed", "-1"),
            ("--seed", "4294967296"),
            ("--seed", str(2**63)),
            ("--seed", "1.5"),
            ("--split", "dev"),
            ("--level", "easy"),
            ("--workers", "0"),
        ]
    ],
    C("generate", "no --out", GEN, "--out"),
    # -- generate: where the file goes
    C("generate", "--out is a file", [*GEN, "--out", "{W}/f"], "is a file", file("f")),
    C("generate", "--out below a file", [*GEN, "--out", "{W}/f/sub"], "is a file", file("f")),
    C("generate", "--out is empty", [*GEN, "--out", ""], "--out is empty"),
    C("generate", "--out where nothing can be made", [*GEN, "--out", "/proc/longhot-x"], "cannot write"),
    C("generate", "OUT/test is a file", [*GEN, "--out", "{W}/g"], "is a file", file("g/test")),
    C(
        "generate",
        "the dataset file's name is a folder",
        [*GEN, "--out", "{W}/g"],
        "a folder is where",
        folder("g/test/test.json.gz"),
    ),
    C(
        "generate",
        "a foreign file at the dataset file's name",
        [*GEN, "--out", "{W}/g"],
        "refusing to overwrite",
        file("g/test/test.json.gz", "my notes\n"),
    ),
    # -- show: the episode file
    C("show", "episode file missing", SHOW, "cannot read"),
    C("show", "episode file is a folder", SHOW, "a folder", folder("e.json.gz")),
    C("show", "empty episode file", SHOW, "empty file", file("e.json.gz", b"")),
    C("show", "not gzip", SHOW, "not a complete gzip", file("e.json.gz", "plain text")),
    C("show", "truncated gzip", SHOW, "not a complete gzip", file("e.json.gz", gzip.compress(b"{" * 999)[:-6])),
    C("show", "gzip of bytes that are not UTF-8", SHOW, "not valid JSON", file("e.json.gz", b"\xff\xfe", True)),
    C("show", "gzip of text that is not JSON", SHOW, "not valid JSON", file("e.json.gz", "{oops", True)),
    C("show", "JSON list at the top", SHOW, "must be a JSON object", file("e.json.gz", "[1, 2]", True)),
    C("show", "JSON nested 200,000 deep", SHOW, "nested too deeply", file("e.json.gz", deep(), True)),
    C("show", "NaN in an episode", SHOW, "NaN", dataset(lambda d: d["episodes"][0].update(g_ref="NAN"), nan="NAN")),
    C("show", "Infinity in the header", SHOW, "Infinity", file("e.json.gz", '{"seed": Infinity}', True)),
    C("show", "gzip bomb (300 MB of spaces)", SHOW, "inflates past", gzip_bomb("e.json.gz", 300 * 2**20)),
    C("show", "a 65 MB episode file", SHOW, "larger than an episode file", sparse("e.json.gz", 65 * 2**20)),
    C("show", "a pickle payload as the episode file", SHOW, "not a complete gzip", file("e.json.gz", PICKLE_PAYLOAD)),
    C("show", "a gzipped pickle payload", SHOW, "not valid JSON", file("e.json.gz", PICKLE_PAYLOAD, True)),
    # -- show: the header
    C("show", "header field missing", SHOW, "'seed' is missing", dataset(lambda d: d.pop("seed"))),
    C("show", "header seed -5", SHOW, "'seed' must be", header("seed", -5)),
    C("show", "header seed 2^32", SHOW, "'seed' must be", header("seed", 2**32)),
    C("show", "header seed true", SHOW, "'seed' must be int", header("seed", True)),
    C("show", "0 episodes", SHOW, "'count' must be", dataset(lambda d: d.update(count=0, episodes=[]))),
    C("show", "header count disagrees", SHOW, "header count 3", header("count", 3)),
    C("show", "wrong format name", SHOW, "'format'", header("format", "habitat")),
    C("show", "format_version 2", SHOW, "'format_version'", header("format_version", 2)),
    C("show", "another generator version", SHOW, "'generator_version'", header("generator_version", "0")),
    C("show", "unknown split", SHOW, "'split'", header("split", "dev")),
    C("show", "unknown level", SHOW, "'level'", header("level", "easy")),
    C("show", "K 99 in the header", SHOW, "'num_objects'", header("num_objects", 99)),
    C("show", "extra header field", SHOW, "not a dataset field", header("comment", "hi")),
    C("show", "episodes not a list", SHOW, "'episodes' must be a list", header("episodes", {"0": 1})),
    # -- show: an episode
    C("show", "episode is a number", SHOW, "must be a JSON object", dataset(lambda d: d["episodes"].__setitem__(0, 7))),
    C("show", "episode field missing", SHOW, "'goal' is missing", dataset(lambda d: d["episodes"][0].pop("goal"))),
    C("show", "extra episode field", SHOW, "not an episode field", episode("note", 1)),
    C("show", "three targets for K=4", SHOW, "'targets'", episode("targets", [[1.0, 1.0]] * 3)),
    C("show", "unknown scene family", SHOW, "scene_family", episode("scene_family", "evil")),
    C("show", "scene seed 10^12", SHOW, "scene_seed", episode("scene_seed", 10**12)),
    C("show", "scene seed of another split", SHOW, "scene_seed", episode("scene_seed", 5)),
    C("show", "wrong G_ref", SHOW, "g_ref", episode("g_ref", 1.0)),
    C("show", "start yaw 7 rad", SHOW, "start_yaw", episode("start_yaw", 7.0)),
    C("show", "a string position", SHOW, "'goal'", episode("goal", ["1", "2"])),
    C("show", "repeated episode id", SHOW, "repeated", dataset(lambda d: d["episodes"][1].update(episode_id=d["episodes"][0]["episode_id"]))),
    # -- show: arguments and output
    *[
        C("show", f"{flag} {value}", [*SHOW_OK, "--out", "{W}/p", flag, value], flag)
        for flag, value in [
            ("--index", "2"),
            ("--index", "-1"),
            ("--index", "x"),
            ("--size", "0"),
            ("--size", "1000"),
            ("--pixels-per-metre", "0"),
            ("--pixels-per-metre", "-5"),
            ("--pixels-per-metre", "nan"),
            ("--pixels-per-metre", "inf"),
            ("--pixels-per-metre", "1e5"),
        ]
    ],
    C("show", "no --episode-file", ["show", "--out", "{W}/p"], "--episode-file"),
    C("show", "--out is a file", [*SHOW_OK, "--out", "{W}/f"], "is a file", file("f")),
    C("show", "topdown.png is a folder", [*SHOW_OK, "--out", "{W}/p"], "a folder is where", folder("p/topdown.png")),
    C("show", "a foreign rgb.png", [*SHOW_OK, "--out", "{W}/p"], "refusing to overwrite", file("p/rgb.png", "notes")),
    # -- evaluate: arguments
    C("evaluate", "unknown method", ["evaluate", "--method", "nope", "--split", "test", "--out", "{W}/o"], "--method"),
    C("evaluate", "no --method", ["evaluate", "--split", "test", "--out", "{W}/o"], "--method"),
    C("evaluate", "--split and --episodes-file", [*EVO, "--split", "test"], "not allowed with"),
    C("evaluate", "no episodes named", ["evaluate", "--method", "scripted", "--out", "{W}/o"], "--episodes-file"),
    *[
        C("evaluate", f"{flag} {value}", [*EVO, flag, value], flag)
        for flag, value in [
            ("--objects", "9"),
            ("--seed", "-1"),
            ("--seed", "4294967296"),
            ("--seed", str(2**63)),
            ("--batch", "0"),
            ("--workers", "0"),
            ("--pool-episodes", "0"),
            ("--video", "-1"),
            ("--range", "a:b"),
            ("--range", "5"),
        ]
    ],
    C("evaluate", "--episodes 0", ["evaluate", "--method", "scripted", "--split", "test", "--episodes", "0", "--out", "{W}/o"], "--episodes"),
    C("evaluate", "more videos than episodes", [*EVO, "--video", "5"], "5 videos"),
    C("evaluate", "--range 2:1", [*EVO, "--range", "2:1"], "episode range 2:1"),
    C("evaluate", "--range past the end", [*EVO, "--range", "0:99"], "episode range 0:99"),
    C("evaluate", "--range from -1", [*EVO, "--range", "-1:1"], "--range"),
    C("evaluate", "--range off the batches", [*EVO, "--range", "1:2", "--batch", "2"], "multiples of the batch size"),
    C("evaluate", "--processes for a flat method", [*EVO, "--processes", "2"], "--processes"),
    C("evaluate", "--groups for a flat method", [*EVO, "--groups", "2"], "--groups"),
    C("evaluate", "--closeness for a flat method", [*EVO, "--closeness", "{S}/closeness_cpu"], "--closeness"),
    C("evaluate", "--checkpoint for the scripted agent", [*EVO, "--checkpoint", "{S}/nomap"], "--checkpoint"),
    # -- evaluate: env overrides
    *[
        C("evaluate", f"--set {text}", [*EVO, "--set", text], named)
        for text, named in [
            ("forward_step=.nan", "forward_step"),
            ("hand_capacity=-1", "hand_capacity"),
            ("pickup_radius=-1", "pickup_radius"),
            ("max_steps=0", "max_steps"),
            ("resolution=0", "resolution"),
            ("turn_degrees=.inf", "turn_degrees"),
            ("max_depth=0", "max_depth"),
            ("map_extent=-1", "map_extent"),
            ("reward.success=.nan", "reward.success"),
            ("num_objects=99", "num_objects"),
            ("oracle_map=foo", "oracle_map"),
            ("collision=bar", "collision"),
            ("max_stepz=3", "max_stepz"),
            ("noequals", "malformed"),
            ("render=maybe", "render"),
            ("early_termination=2", "early_termination"),
            (f"max_steps={YAML_PAYLOAD}", "not valid YAML"),
            ("reward={success: &x 1, pick: *x}", "aliases"),
            ("max_steps=" + "[" * 100_000, "nested too deeply"),
        ]
    ],
    # -- evaluate: env config files
    C("evaluate", "--env-config missing", [*EVO, "--env-config", "{W}/c.yaml"], "cannot read config file"),
    C("evaluate", "--env-config is a folder", [*EVO, "--env-config", "{W}/c.yaml"], "a folder", folder("c.yaml")),
    C("evaluate", "--env-config not YAML", [*EVO, "--env-config", "{W}/c.yaml"], "not valid YAML", file("c.yaml", "a: [1,\n")),
    C("evaluate", "--env-config a list", [*EVO, "--env-config", "{W}/c.yaml"], "must be a mapping", file("c.yaml", "- 1\n")),
    C("evaluate", "--env-config YAML payload", [*EVO, "--env-config", "{W}/c.yaml"], "not valid YAML", file("c.yaml", YAML_PAYLOAD)),
    C("evaluate", "--env-config unknown key", [*EVO, "--env-config", "{W}/c.yaml"], "unknown key 'max_stepz'", file("c.yaml", "max_stepz: 3\n")),
    C(
        "evaluate",
        "--env-config billion laughs",
        [*EVO, "--env-config", "{W}/c.yaml"],
        "aliases",
        file("c.yaml", "a: &a [x, x, x, x]\nb: &b [*a, *a, *a, *a]\nc: [*b, *b, *b, *b]\n"),
    ),
    C("evaluate", "--env-config a pickle payload", [*EVO, "--env-config", "{W}/c.yaml"], "not UTF-8", file("c.yaml", PICKLE_PAYLOAD)),
    C("evaluate", "--env-config not UTF-8", [*EVO, "--env-config", "{W}/c.yaml"], "not UTF-8", file("c.yaml", b"\xff\xfe\x00")),
    C("evaluate", "--env-config of 2 MB", [*EVO, "--env-config", "{W}/c.yaml"], "larger than a config file", sparse("c.yaml", 2**21)),
    C("evaluate", "--env-config nested 100,000 deep", [*EVO, "--env-config", "{W}/c.yaml"], "nested too deeply", file("c.yaml", "a: " + deep(100_000))),
    # -- evaluate: checkpoints
    C("evaluate", "--groups for the object-nav task", ["evaluate", "--method", "objectnav", "--episodes-file", "{S}/eps.json.gz", "--out", "{W}/o", "--groups", "2"], "does not take --groups"),
    C("evaluate", "checkpoint folder missing", [*NOMAPO, "{W}/none"], "no checkpoint folder"),
    C("evaluate", "checkpoint is a file", [*NOMAPO, "{W}/f"], "a file", file("f")),
    C("evaluate", "checkpoint folder empty", [*NOMAPO, "{W}/ck"], "not a checkpoint folder", folder("ck")),
    C("evaluate", "meta.json not JSON", [*NOMAPO, "{W}/ck"], "corrupt checkpoint file", checkpoint(write("meta.json", "{oops"))),
    C("evaluate", 'meta.json "step": true', [*NOMAPO, "{W}/ck"], "step must be", checkpoint(json_edit("meta.json", lambda d: d.update(step=True)))),
    C("evaluate", 'meta.json "format": true', [*NOMAPO, "{W}/ck"], "checkpoint format", checkpoint(json_edit("meta.json", lambda d: d.update(format=True)))),
    C("evaluate", "meta.json unknown agent", [*NOMAPO, "{W}/ck"], "unknown agent", checkpoint(json_edit("meta.json", lambda d: d.update(agent="evil")))),
    C("evaluate", 'meta.json "resumable": "yes"', [*NOMAPO, "{W}/ck"], "resumable", checkpoint(json_edit("meta.json", lambda d: d.update(resumable="yes")))),
    C("evaluate", "meta.json nested 200,000 deep", [*NOMAPO, "{W}/ck"], "nested too deeply", checkpoint(write("meta.json", deep()))),
    C("evaluate", "meta.json a pickle payload", [*NOMAPO, "{W}/ck"], "corrupt checkpoint file", checkpoint(write("meta.json", PICKLE_PAYLOAD))),
    C("evaluate", "train_config.json a pickle payload", [*NOMAPO, "{W}/ck"], "corrupt checkpoint file", checkpoint(write("train_config.json", PICKLE_PAYLOAD))),
    C("evaluate", "env_config.json a YAML payload", [*NOMAPO, "{W}/ck"], "corrupt checkpoint file", checkpoint(write("env_config.json", YAML_PAYLOAD))),
    C("evaluate", "params/_METADATA a pickle payload", [*NOMAPO, "{W}/ck"], "corrupt or mismatched checkpoint arrays", checkpoint(write("params/_METADATA", PICKLE_PAYLOAD))),
    C("evaluate", "train_config.json with NaN", [*NOMAPO, "{W}/ck"], "corrupt checkpoint file", checkpoint(write("train_config.json", '{"lr": NaN}'))),
    C("evaluate", "env_config.json forward_step -1", [*NOMAPO, "{W}/ck"], "forward_step", checkpoint(json_edit("env_config.json", lambda d: d.update(forward_step=-1)))),
    C("evaluate", "the F_O checkpoint to a flat method", [*NOMAPO, "{S}/closeness_cpu"], "closeness"),
    C("evaluate", "the object-nav checkpoint to nomap", [*NOMAPO, "{S}/objectnav"], "holds a 'objectnav' agent"),
    C("evaluate", "a nomap checkpoint to oraclemap-occ", ["evaluate", "--method", "oraclemap-occ", "--episodes-file", "{S}/eps.json.gz", "--workers", "1", "--out", "{W}/o", "--checkpoint", "{S}/nomap"], "holds a 'nomap' agent"),
    C("evaluate", "NoMap arrays relabelled oraclemap_occ", ["evaluate", "--method", "oraclemap-occ", "--episodes-file", "{S}/eps.json.gz", "--workers", "1", "--out", "{W}/o", "--checkpoint", "{W}/ck"], "corrupt or mismatched checkpoint arrays", checkpoint(relabel)),
    C("evaluate", "network size relabelled", [*NOMAPO, "{W}/ck"], "corrupt or mismatched checkpoint arrays", checkpoint(json_edit("train_config.json", lambda d: _set(d, "network.hidden_size", 256)))),
    C("evaluate", "params/ missing", [*NOMAPO, "{W}/ck"], "params/ is missing", checkpoint(lambda p: shutil.rmtree(p / "params"))),
    C("evaluate", "params/ overwritten with garbage", [*NOMAPO, "{W}/ck"], "corrupt or mismatched checkpoint arrays", checkpoint(garbage_params)),
    C("evaluate", "K=2 episodes for a K=4 agent", [*NOMAP[:4], "{S}/eps_k2.json.gz", "--workers", "1", "--out", "{W}/o", "--checkpoint", "{S}/nomap"], "K=4"),
    C("evaluate", "--set resolution=32 against the checkpoint's 64", [*NOMAPO, "{S}/nomap", "--set", "resolution=32"], "resolution"),
    C("evaluate", "--env-config render: false against the checkpoint", [*NOMAPO, "{S}/nomap", "--env-config", "{W}/c.yaml"], "render", file("c.yaml", "render: false\n")),
    C("evaluate", "run folder without a complete checkpoint", [*NOMAPO, "{W}/r"], "without any complete checkpoint", folder("r/checkpoints")),
    C("evaluate", "objectnav with --closeness", ["evaluate", "--method", "objectnav", "--episodes-file", "{S}/eps.json.gz", "--out", "{W}/o", "--closeness", "{S}/closeness_cpu"], "does not take --closeness"),
    C("evaluate", "objectnav with --set", ["evaluate", "--method", "objectnav", "--episodes-file", "{S}/eps.json.gz", "--out", "{W}/o", "--checkpoint", "{S}/objectnav", "--set", "max_steps=3"], "--set"),
    C("evaluate", "objectnav with the nomap checkpoint", ["evaluate", "--method", "objectnav", "--episodes-file", "{S}/eps.json.gz", "--out", "{W}/o", "--checkpoint", "{S}/nomap"], "not 'objectnav'"),
    C("evaluate", "--checkpoint for colour object-nav HTP", ["evaluate", "--method", "htp-nearest-frontier-colour-nav", "--episodes-file", "{S}/eps.json.gz", "--workers", "1", "--out", "{W}/o", "--checkpoint", "{S}/objectnav"], "does not take --checkpoint"),
    C("evaluate", "HTP with a NoMap checkpoint as F_O", ["evaluate", "--method", "htp-nearest-frontier-colour-nav", "--episodes-file", "{S}/eps.json.gz", "--workers", "1", "--out", "{W}/o", "--closeness", "{S}/nomap"], "closeness"),
    C("evaluate", "--exploration for a flat method", [*EVO, "--exploration", "{S}/exploration_cpu"], "--exploration"),
    C("evaluate", "--exploration for HTP-NearestFrontier", ["evaluate", "--method", "htp-nearest-frontier-oracle-closeness-colour-nav", "--episodes-file", "{S}/eps.json.gz", "--workers", "1", "--out", "{W}/o", "--exploration", "{S}/exploration_cpu"], "does not take --exploration"),
    C("evaluate", "HTP-CNN with the F_O checkpoint as F_E", ["evaluate", "--method", "htp-cnn-oracle-closeness-colour-nav", "--episodes-file", "{S}/eps.json.gz", "--workers", "1", "--out", "{W}/o", "--exploration", "{S}/closeness_cpu"], "not 'exploration'"),
    C("evaluate", "HTP-CNN with a missing F_E folder", ["evaluate", "--method", "htp-cnn-oracle-closeness-colour-nav", "--episodes-file", "{S}/eps.json.gz", "--workers", "1", "--out", "{W}/o", "--exploration", "{W}/none"], "no checkpoint folder there"),
    # -- evaluate: HTP agent overrides (--set htp.KEY=VALUE, the ablations' switches among them)
    *[
        C("evaluate", f"--set {text}", ["evaluate", "--method", "htp-nearest-frontier-oracle-closeness-colour-nav", "--episodes-file", "{S}/eps.json.gz", "--workers", "1", "--out", "{W}/o", "--set", text], named)
        for text, named in [
            ("htp.graph_mem=false", "unknown key 'htp.graph_mem'"),
            ("htp.random_nav_fraction=1.5", "htp.random_nav_fraction"),
            ("htp.random_closeness=yes please", "htp.random_closeness"),
            ("htp.sweep_radius=-2", "htp.sweep_radius"),
            ("htp.graph.num_directions=x", "htp.graph.num_directions"),
        ]
    ],
    C("evaluate", "--set htp.KEY for a flat method", [*EVO, "--set", "htp.wander=false"], "not an HTP variant"),
    # -- evaluate: where metrics.json goes
    C("evaluate", "--out is a file", [*EV, "--out", "{W}/f"], "is a file", file("f")),
    C("evaluate", "--out below a file", [*EV, "--out", "{W}/f/o"], "is a file", file("f")),
    C("evaluate", "metrics.json is a folder", [*EV, "--out", "{W}/o"], "a folder is where", folder("o/metrics.json")),
    C("evaluate", "a foreign metrics.json", [*EV, "--out", "{W}/o"], "refusing to overwrite", file("o/metrics.json", "my notes")),
    C("evaluate", "--out is empty", [*EV, "--out", ""], "--out is empty"),
    C("evaluate", "--out where nothing can be made", [*EV, "--out", "/proc/longhot-x"], "cannot write"),
    C("evaluate", "OUT/videos is a file", [*EVO, "--video", "1"], "is a file", file("o/videos")),
    C("evaluate", "an episode file of 0 episodes", [*EV[:4], "{W}/e.json.gz", "--out", "{W}/o"], "'count' must be", dataset(lambda d: d.update(count=0, episodes=[]))),
    # -- merge: the parts
    C("merge", "no parts", ["merge", "--out", "{W}/m"], "parts"),
    C("merge", "part missing", [*MERGE, "{W}/p", "--out", "{W}/m"], "no metrics document"),
    C("merge", "part is an empty folder", [*MERGE, "{W}/p", "--out", "{W}/m"], "no metrics document", folder("p")),
    C("merge", "part not JSON", [*MERGE, "{W}/p", "--out", "{W}/m"], "not a valid metrics document", file("p/metrics.json", "{oops")),
    C("merge", "part is a JSON list", [*MERGE, "{W}/p", "--out", "{W}/m"], "not a metrics document", file("p/metrics.json", "[]")),
    C("merge", "part with NaN", [*MERGE, "{W}/p", "--out", "{W}/m"], "NaN", file("p/metrics.json", '{"records": [], "x": NaN}')),
    C("merge", "part nested 200,000 deep", [*MERGE, "{W}/p", "--out", "{W}/m"], "nested too deeply", file("p/metrics.json", deep())),
    C("merge", "a 300 MB part", [*MERGE, "{W}/p", "--out", "{W}/m"], "larger than a metrics document", both(folder("p"), sparse("p/metrics.json", 300 * 2**20))),
    C("merge", "a pickle payload as a part", [*MERGE, "{W}/p", "--out", "{W}/m"], "not a valid metrics document", file("p/metrics.json", PICKLE_PAYLOAD)),
    C("merge", "records not a list", [*MERGE, "{W}/p", "--out", "{W}/m"], "no records", part("p", lambda d: d.update(records={}))),
    C("merge", "a record not an object", [*MERGE, "{W}/p", "--out", "{W}/m"], "records[0]", part("p", lambda d: d["records"].__setitem__(0, 3))),
    C("merge", "a record without success", [*MERGE, "{W}/p", "--out", "{W}/m"], "'success'", part("p", lambda d: d["records"][0].pop("success"))),
    C("merge", 'success "yes"', [*MERGE, "{W}/p", "--out", "{W}/m"], "'success'", part("p", rec("success", "yes"))),
    C("merge", "success 0.5", [*MERGE, "{W}/p", "--out", "{W}/m"], "0 or 1", part("p", rec("success", 0.5))),
    C("merge", 'spl "nan"', [*MERGE, "{W}/p", "--out", "{W}/m"], "'spl'", part("p", rec("spl", "nan"))),
    C("merge", "episode_id a number", [*MERGE, "{W}/p", "--out", "{W}/m"], "'episode_id'", part("p", rec("episode_id", 7))),
    C("merge", "method missing", [*MERGE, "{W}/p", "--out", "{W}/m"], "'method'", part("p", lambda d: d.pop("method"))),
    C("merge", "env_config a string", [*MERGE, "{W}/p", "--out", "{W}/m"], "'env_config'", part("p", lambda d: d.update(env_config="x"))),
    C("merge", "settings a list", [*MERGE, "{W}/p", "--out", "{W}/m"], "'settings'", part("p", lambda d: d.update(settings=[]))),
    C("merge", "seconds -1", [*MERGE, "{W}/p", "--out", "{W}/m"], "'seconds'", part("p", lambda d: d.update(seconds=-1))),
    C("merge", "no source", [*MERGE, "{W}/p", "--out", "{W}/m"], "not a part", part("p", lambda d: d.pop("source"))),
    C("merge", "range not a list", [*MERGE, "{W}/p", "--out", "{W}/m"], "source.range", part("p", lambda d: d["source"].update(range=1))),
    C("merge", "range of strings", [*MERGE, "{W}/p", "--out", "{W}/m"], "source.range", part("p", lambda d: d["source"].update(range=["1", "2"]))),
    C("merge", "range 2:1", [*MERGE, "{W}/p", "--out", "{W}/m"], "not within", part("p", lambda d: d["source"].update(range=[2, 1]))),
    C("merge", "of a string", [*MERGE, "{W}/p", "--out", "{W}/m"], "not within", part("p", lambda d: d["source"].update(of="2"))),
    C("merge", "records and range disagree", [*MERGE, "{W}/p", "--out", "{W}/m"], "records for the range", part("p", lambda d: d.update(records=[]))),
    C("merge", "another seed", [*MERGE, "{W}/p", "--out", "{W}/m"], "settings.seed", part("p", lambda d: d["settings"].update(seed=1))),
    C("merge", "another batch", [*MERGE, "{W}/p", "--out", "{W}/m"], "settings.batch", part("p", lambda d: d["settings"].update(batch=2))),
    C("merge", "another episode file's content", [*MERGE, "{W}/p", "--out", "{W}/m"], "settings.episodes_sha256", part("p", lambda d: d["settings"].update(episodes_sha256="1" * 64))),
    C("merge", "no settings in one part", [*MERGE, "{W}/p", "--out", "{W}/m"], "settings", part("p", lambda d: d.pop("settings"))),
    C("merge", "another env config", [*MERGE, "{W}/p", "--out", "{W}/m"], "env_config.max_steps", part("p", lambda d: d["env_config"].update(max_steps=5))),
    C("merge", "another method", [*MERGE, "{W}/p", "--out", "{W}/m"], "method differs", part("p", lambda d: d.update(method="nomap"))),
    C("merge", "another checkpoint", [*MERGE, "{W}/p", "--out", "{W}/m"], "checkpoint differs", part("p", lambda d: d.update(checkpoint="ck"))),
    C("merge", "another commit", [*MERGE, "{W}/p", "--out", "{W}/m"], "commit differs", part("p", lambda d: d.update(commit="abc"))),
    C("merge", "another episode file", [*MERGE, "{W}/p", "--out", "{W}/m"], "source.episodes_file", part("p", lambda d: d["source"].update(episodes_file="x.json.gz"))),
    C("merge", "another number of episodes", [*MERGE, "{W}/p", "--out", "{W}/m"], "source.of", part("p", lambda d: d["source"].update(of=3))),
    C("merge", "one part twice", ["merge", "{S}/a", "{S}/a", "{S}/b", "--out", "{W}/m"], "overlaps"),
    C("merge", "a gap between parts", ["merge", "{W}/x", "{W}/y", "--out", "{W}/m"], "leaves episodes 1:2 out", both(part("x", doc=make_part(0, 1, 3)), part("y", doc=make_part(2, 3, 3)))),
    C("merge", "one part, episodes missing", ["merge", "{S}/b", "--out", "{W}/m"], "0:1 missing"),
    C("merge", "a whole run, not a part", ["merge", "{S}/whole", "--out", "{W}/m"], "not a part"),
    C("merge", "an episode in two parts", [*MERGE, "{W}/p", "--out", "{W}/m"], "is also in", part("p", rec("episode_id", "test-default-k4-s0-00000"))),
    C("merge", "HTP counts of the wrong type", [*MERGE, "{W}/p", "--out", "{W}/m"], "htp.agent_steps", part("p", lambda d: d.update(htp={"agent_steps": "x"}))),
    C("merge", "an HTP part with a flat one", [*MERGE, "{W}/p", "--out", "{W}/m"], "HTP set-up", part("p", lambda d: d.update(htp={"agent_steps": 1, "agent_steps_per_second": 1.0}))),
    # -- merge: where the merged file goes
    C("merge", "--out is a part's folder", ["merge", "{W}/a", "{S}/b", "--out", "{W}/a"], "folder of the part", part("a", doc=make_part(0, 1, 2))),
    C("merge", "--out is a file", ["merge", "{S}/a", "{S}/b", "--out", "{W}/f"], "is a file", file("f")),
    C("merge", "merged metrics.json is a folder", ["merge", "{S}/a", "{S}/b", "--out", "{W}/m"], "a folder is where", folder("m/metrics.json")),
    C("merge", "a foreign metrics.json at --out", ["merge", "{S}/a", "{S}/b", "--out", "{W}/m"], "refusing to overwrite", file("m/metrics.json", "notes")),
    C("merge", "--out is empty", ["merge", "{S}/a", "{S}/b", "--out", ""], "--out is empty"),
    # -- export
    C("export", "--out holds other files", [*EXP, "{W}/v"], "not empty", file("v/runs/n.txt")),
    C("export", "--out .", [*EXP, "."], "not empty", file("notes.txt")),
    C("export", "--out is the checkpoint", [*EXP, "{S}/nomap"], "onto the checkpoint itself"),
    C("export", "--out holds the checkpoint", [*EXP, "{S}"], "is or holds the checkpoint"),
    C("export", "--out inside the checkpoint", [*EXP, "{S}/nomap/policy"], "inside the checkpoint"),
    C("export", "--out is the run folder exported", ["export", "--checkpoint", "{W}/run", "--out", "{W}/run"], "is or holds the checkpoint", run_folder()),
    C("export", "--force over foreign files", [*EXP, "{W}/v", "--force"], "not a previous policy-only export", file("v/notes.txt")),
    C("export", "--force over a resumable checkpoint", [*EXP, "{W}/run/checkpoints/update_00000001", "--force"], "not a previous policy-only export", run_folder()),
    C("export", "--force over an export with extra files", [*EXP, "{W}/ck", "--force"], "not a previous policy-only export", checkpoint(write("notes.txt", "mine"))),
    C("export", "checkpoint missing", ["export", "--checkpoint", "{W}/none", "--out", "{W}/x"], "no checkpoint folder"),
    C("export", "the F_O checkpoint", ["export", "--checkpoint", "{S}/closeness_cpu", "--out", "{W}/x"], "closeness"),
    C("export", "run folder without checkpoints", ["export", "--checkpoint", "{W}/r", "--out", "{W}/x"], "without any complete checkpoint", folder("r/checkpoints")),
    C("export", "meta.json not JSON", ["export", "--checkpoint", "{W}/ck", "--out", "{W}/x"], "corrupt checkpoint file", checkpoint(write("meta.json", "{oops"))),
    C("export", "--out is a file", [*EXP, "{W}/f"], "is a file", file("f")),
    C("export", "--out below a file", [*EXP, "{W}/f/x"], "is a file", file("f")),
    C("export", "--out is empty", [*EXP, ""], "--out is empty"),
    C("export", "no --out", ["export", "--checkpoint", "{S}/nomap"], "--out"),
    # -- train: configs and overrides
    C("train", "no --config", ["train", "--out", "{W}/r"], "--config is required"),
    C("train", "--config missing", ["train", "--config", "{W}/c.yaml", "--out", "{W}/r"], "cannot read config file"),
    C("train", "--config not YAML", ["train", "--config", "{W}/c.yaml", "--out", "{W}/r"], "not valid YAML", file("c.yaml", "a: [\n")),
    C("train", "--config a list", ["train", "--config", "{W}/c.yaml", "--out", "{W}/r"], "must be a mapping", file("c.yaml", "- 1\n")),
    C("train", "--config a pickle payload", ["train", "--config", "{W}/c.yaml", "--out", "{W}/r"], "not UTF-8", file("c.yaml", PICKLE_PAYLOAD)),
    C("train", "--resume, a YAML payload as train_config.json", ["train", "--resume", "--out", "{W}/run"], "unreadable", run_folder(write("train_config.json", YAML_PAYLOAD))),
    C("train", "--resume, a pickle payload as meta.json", ["train", "--resume", "--out", "{W}/run"], "none of its 1 checkpoints", run_folder(write("checkpoints/update_00000001/meta.json", PICKLE_PAYLOAD))),
    C("train", "--config YAML payload", ["train", "--config", "{W}/c.yaml", "--out", "{W}/r"], "not valid YAML", file("c.yaml", YAML_PAYLOAD)),
    *[
        C("train", text, [*TRAIN, text], named)
        for text, named in [
            ("num_envz=8", "num_envz"),
            ("lr", "malformed"),
            ("lr=.nan", "lr"),
            ("lr=-1", "lr"),
            ("gamma=2", "gamma"),
            ("seed=-1", "seed"),
            ("seed=4294967296", "seed"),
            ("episode_seed=-1", "episode_seed"),
            ("num_envs=0", "num_envs"),
            ("num_envs=7", "num_minibatches"),
            ("total_env_steps=0", "total_env_steps"),
            ('env_overrides=["forward_step=.nan"]', "forward_step"),
            ('env_overrides=["hand_capacity=-1"]', "hand_capacity"),
            (f"env_overrides=[{json.dumps('max_steps=' + YAML_PAYLOAD)}]", "not valid YAML"),
            (f"lr={YAML_PAYLOAD}", "not valid YAML"),
        ]
    ],
    # -- train: options
    *[
        C("train", f"{flag} {value}", [*TRAIN, flag, value], flag)
        for flag, value in [
            ("--checkpoint-every", "0"),
            ("--keep", "0"),
            ("--max-updates", "0"),
            ("--time-limit", "nan"),
            ("--time-limit", "-1"),
            ("--time-limit", "inf"),
            ("--devices", "0"),
            ("--process-id", "-1"),
        ]
    ],
    C("train", "--devices 99", [*TRAIN, *("--devices", "99")], "devices"),
    C("train", "--process-id past --num-processes", [*TRAIN, "--coordinator", "localhost:1", "--num-processes", "2", "--process-id", "5"], "--process-id must be in"),
    C("train", "--coordinator alone", [*TRAIN, "--coordinator", "localhost:1"], "go together"),
    # -- train: run folders
    C("train", "--resume on a folder that is not a run", ["train", "--resume", "--out", "{W}/r"], "not a run folder", folder("r")),
    C("train", "--resume with a corrupt train_config.json", ["train", "--resume", "--out", "{W}/run"], "unreadable", run_folder(write("train_config.json", "{oops"))),
    C("train", "--resume with another config", ["train", "--resume", "--out", "{W}/run", "lr=1e-3"], "differing keys", run_folder()),
    C("train", "--resume when no checkpoint can be read", ["train", "--resume", "--out", "{W}/run"], "none of its 1 checkpoints", run_folder(lambda r: garbage_params(r / "checkpoints" / "update_00000001"))),
    C("train", "--out is a file", [*TRAIN[:3], "--out", "{W}/f", *TINY], "is a file", file("f")),
    C("train", "--out holds other files", [*TRAIN[:3], "--out", "{W}/v", *TINY], "not empty and not a run folder", file("v/notes.txt")),
    C("train", "--out holds a run", [*TRAIN[:3], "--out", "{W}/run", *TINY], "already holds a run", run_folder()),
    C("train", "--out is empty", [*TRAIN[:3], "--out", "", *TINY], "--out is empty"),
    # -- demo
    C("demo", "--episodes 0", ["demo", "--episodes", "0", "--out", "{W}/d"], "--episodes"),
    C("demo", "--htp-episodes past --episodes", [*DEMO, "--htp-episodes", "5", "--out", "{W}/d"], "--htp-episodes"),
    C("demo", "--htp-episodes -1", [*DEMO, "--htp-episodes", "-1", "--out", "{W}/d"], "--htp-episodes"),
    C("demo", "--closeness missing", [*DEMO, "--closeness", "{W}/none", "--out", "{W}/d"], "no closeness checkpoint"),
    C("demo", "--checkpoint missing", [*DEMO, "--checkpoint", "{W}/none", "--out", "{W}/d"], "no NoMap checkpoint"),
    C("demo", "--checkpoint the F_O checkpoint", [*DEMO, "--checkpoint", "{S}/closeness_cpu", "--out", "{W}/d"], "closeness"),
    C("demo", "--workers 0", [*DEMO, "--workers", "0", "--out", "{W}/d"], "--workers"),
    C("demo", "--out is a file", [*DEMO, "--out", "{W}/f"], "is a file", file("f")),
    C("demo", "a foreign metrics.json", [*DEMO, "--out", "{W}/d"], "refusing to overwrite", file("d/nomap/metrics.json", "notes")),
]

if os.geteuid() != 0:  # the superuser may write anywhere: these refusals exist for other users only
    CASES += [
        C("generate", "--out in a read-only folder", [*GEN, "--out", "{W}/ro/g"], "permission denied", lambda w, s: (w / "ro").mkdir(mode=0o555)),
        C("evaluate", "--out in a read-only folder", [*EV, "--out", "{W}/ro/o"], "permission denied", lambda w, s: (w / "ro").mkdir(mode=0o555)),
    ]

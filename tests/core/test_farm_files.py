"""The render-farm files: the Flamenco job type and its documentation.

Parse-level checks of ``farm/flamenco/expressive_render.js`` (no Flamenco
here): it defines ``JOB_TYPE`` with a label, a description and settings, and
a ``compileJob(job)``; every ``settings.<key>`` it reads is a declared
setting; its Blender command runs headless on the frame chunks. Where
``node`` is on PATH the file is also syntax-checked and ``compileJob`` is run
against small stand-ins of Flamenco's ``author`` and ``frameChunker``.
"""

import json
import os
import re
import shutil
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
JOB_FILE = os.path.join(ROOT, "farm", "flamenco", "expressive_render.js")
FARMS_DOC = os.path.join(ROOT, "docs", "farms.md")


@pytest.fixture(scope="module")
def source():
    with open(JOB_FILE, encoding="utf-8") as fh:
        return fh.read()


def _strip_comments(js):
    js = re.sub(r"/\*.*?\*/", "", js, flags=re.S)
    return re.sub(r"(^|\s)//[^\n]*", r"\1", js)


def _balanced(text, start, open_ch="{", close_ch="}"):
    """The text from ``text[start]`` (an opening bracket) to its matching close.

    Skips brackets inside string literals (", ', `).
    """
    assert text[start] == open_ch, text[start:start + 20]
    depth, i, quote = 0, start, None
    while i < len(text):
        c = text[i]
        if quote:
            if c == "\\":
                i += 2
                continue
            if c == quote:
                quote = None
        elif c in "\"'`":
            quote = c
        elif c == open_ch:
            depth += 1
        elif c == close_ch:
            depth -= 1
            if depth == 0:
                return text[start:i + 1]
        i += 1
    raise AssertionError("unbalanced %s from offset %d" % (open_ch, start))


def _job_type(js):
    m = re.search(r"\bconst\s+JOB_TYPE\s*=\s*\{", js)
    assert m, "the job type file must define 'const JOB_TYPE = {...}'"
    return _balanced(js, m.end() - 1)


def _setting_keys(job_type):
    m = re.search(r"\bsettings\s*:\s*\[", job_type)
    assert m, "JOB_TYPE has no settings list"
    block = _balanced(job_type, m.end() - 1, "[", "]")
    return re.findall(r"\bkey\s*:\s*\"([A-Za-z_][A-Za-z0-9_]*)\"", block)


def test_job_type_has_label_description_and_settings(source):
    js = _strip_comments(source)
    jt = _job_type(js)
    head = jt[:jt.index("settings")]
    label = re.search(r"\blabel\s*:\s*\"([^\"]+)\"", head)
    assert label and label.group(1).strip(), "JOB_TYPE needs a label"
    assert re.search(r"\bdescription\s*:", head), "JOB_TYPE needs a description"
    keys = _setting_keys(jt)
    assert len(keys) == len(set(keys)), "duplicate setting keys: %s" % keys
    for needed in ("blendfile", "frames", "chunk_size", "render_output_root",
                   "render_output_path", "resolution_percentage"):
        assert needed in keys, "missing setting %r (have %s)" % (needed, keys)


def test_compile_job_reads_only_declared_settings(source):
    js = _strip_comments(source)
    assert re.search(r"\bfunction\s+compileJob\s*\(\s*job\s*\)", js), "no compileJob(job) function"
    keys = set(_setting_keys(_job_type(js)))
    used = set(re.findall(r"\bsettings\.([A-Za-z_][A-Za-z0-9_]*)", js))
    assert used, "compileJob reads no settings"
    undeclared = sorted(used - keys)
    assert not undeclared, "settings used but not declared in JOB_TYPE.settings: %s" % undeclared


def test_blender_command_is_headless_on_frame_chunks(source):
    js = _strip_comments(source)
    assert re.search(r"frameChunker\(\s*settings\.frames\s*,\s*settings\.chunk_size\s*\)", js), \
        "frames must be split with frameChunker(settings.frames, settings.chunk_size)"
    m = re.search(r"author\.Command\(\s*\"blender-render\"\s*,\s*\{", js)
    assert m, "no blender-render command"
    cmd = _balanced(js, m.end() - 1)
    assert re.search(r"argsBefore\s*:\s*\[[^\]]*\"-b\"", cmd), "Blender must run with -b (background)"
    assert re.search(r"blendfile\s*:\s*settings\.blendfile", cmd)
    frames = ("--render-frame" in cmd) or all(a in cmd for a in ('"-s"', '"-e"', '"-a"'))
    assert frames, "the command must render frames (--render-frame, or -s/-e/-a)"
    # The frame argument comes from the loop over chunks, not a constant.
    loop = re.search(r"for\s*\(\s*(?:const|let|var)\s+(\w+)\s+of\s+chunks\s*\)", js)
    assert loop, "no loop over the frame chunks"
    chunk_var = loop.group(1)
    derived = re.findall(r"(?:const|let|var)\s+(\w+)\s*=\s*%s\b" % chunk_var, js)
    assert any(re.search(r"\b%s\b" % v, cmd) for v in [chunk_var] + derived), \
        "the Blender command does not use the chunk's frames"


def test_node_syntax_check(source):
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not on PATH: JavaScript syntax not checked (parse-level checks still run)")
    proc = subprocess.run([node, "--check", JOB_FILE], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr


#: Runs compileJob with stand-ins for Flamenco's globals; prints the tasks as JSON.
HARNESS = r"""
const fs = require("fs"), vm = require("vm");
const [file, settingsJson] = process.argv.slice(1);  // node -e: no script path in argv
function explode(spec) {
  const frames = new Set();
  for (const part of spec.replaceAll("..", "-").split(",")) {
    const se = part.split("-").map(s => parseInt(s.trim(), 10));
    for (let f = se[0]; f <= se[se.length - 1]; f++) frames.add(f);
  }
  return [...frames].sort((a, b) => a - b);
}
function merge(frames) {
  const out = []; let a = frames[0], p = frames[0];
  const push = (x, y) => { if (x === y) out.push(`${x}`); else if (x + 1 === y) out.push(`${x}`, `${y}`); else out.push(`${x}-${y}`); };
  for (const f of frames.slice(1)) { if (f > p + 1) { push(a, p); a = f; } p = f; }
  push(a, p); return out.join(",");
}
const sandbox = {
  print: () => {},
  formatTimestampLocal: () => "2026-01-01_120000",
  frameChunker: (spec, size) => { const f = explode(spec), out = [];
    for (let i = 0; i < f.length; i += size) out.push(merge(f.slice(i, i + size))); return out; },
  author: {
    Task: (name, type) => ({ name, type, commands: [], addCommand(c) { this.commands.push(c); } }),
    Command: (name, params) => ({ name, params }),
  },
};
vm.createContext(sandbox);
const api = vm.runInContext(fs.readFileSync(file, "utf8") + "\n;({JOB_TYPE, compileJob})", sandbox);
const tasks = [];
const job = { settings: JSON.parse(settingsJson), created: new Date(), addTask: t => tasks.push(t) };
try {
  api.compileJob(job);
  console.log(JSON.stringify({ tasks, settings: job.settings }));
} catch (e) {
  console.log(JSON.stringify({ error: String(e) }));
}
"""


def _compile(settings):
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not on PATH: compileJob not run (parse-level checks still run)")
    proc = subprocess.run([node, "-e", HARNESS, JOB_FILE, json.dumps(settings)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


BASE = {"frames": "1-10", "chunk_size": 4, "resolution_percentage": 0, "check_extension": True,
        "render_output_root": "/farm/out", "add_path_components": 0,
        "render_output_path": "/farm/out/shot/{timestamp}/######",
        "blendfile": "/farm/shot.blend", "format": "PNG"}


def test_compile_job_chunks_frames_into_headless_blender_tasks():
    res = _compile(BASE)
    assert "error" not in res, res
    tasks = res["tasks"]
    # Flamenco's chunker writes a run of two frames as a list: "9,10".
    assert [t["name"] for t in tasks] == ["render-1-4", "render-5-8", "render-9,10"]
    for t, frames in zip(tasks, ("1..4", "5..8", "9,10")):
        assert t["type"] == "blender"
        (cmd,) = t["commands"]
        p = cmd["params"]
        assert cmd["name"] == "blender-render" and p["exe"] == "{blender}"
        assert "-b" in p["argsBefore"] and p["blendfile"] == "/farm/shot.blend"
        args = p["args"]
        assert args[args.index("--render-frame") + 1] == frames
        assert args[args.index("--render-output") + 1] == "/farm/out/shot/2026-01-01_120000/######"
        # The extension check runs before rendering, and a failure stops Blender.
        assert args.index("--python-exit-code") < args.index("--python-expr") < args.index("--render-frame")
        assert "expressive" in args[args.index("--python-expr") + 1]
        assert not any("resolution_percentage" in a for a in args)
    assert res["settings"]["render_output_path"].startswith("/farm/out/shot/2026-01-01_120000")


def test_compile_job_options_and_bad_input():
    res = _compile(dict(BASE, frames="1-3,7", chunk_size=2, resolution_percentage=50,
                        check_extension=False))
    assert "error" not in res, res
    args = [t["commands"][0]["params"]["args"] for t in res["tasks"]]
    assert [a[a.index("--render-frame") + 1] for a in args] == ["1,2", "3,7"]
    for a in args:
        exprs = [a[i + 1] for i, x in enumerate(a) if x == "--python-expr"]
        assert exprs == ["import bpy; bpy.context.scene.render.resolution_percentage = 50"]
    assert "movie format" in _compile(dict(BASE, format="FFMPEG"))["error"]
    assert "chunk_size" in _compile(dict(BASE, chunk_size=0))["error"]


def test_farms_doc_names_the_job_file_and_worker_install():
    with open(FARMS_DOC, encoding="utf-8") as fh:
        doc = fh.read()
    assert "farm/flamenco/expressive_render.js" in doc
    assert "blender --command extension install-file -r user_default -e" in doc
    assert "python -m expressive_addon render" in doc
    assert "Deadline" in doc

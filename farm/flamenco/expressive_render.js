// SPDX-License-Identifier: GPL-3.0-or-later
//
// Flamenco 3 job type: render a frame range of a .blend that uses the
// Expressive Rendering extension, in chunks of frames, one `blender -b` per
// chunk. Install: copy this file into the `scripts` folder next to the
// flamenco-manager executable and restart the Manager (docs/farms.md).
//
// Nothing here is specific to the extension except the optional check that it
// is enabled on the worker: its per-frame work (descriptor refresh before each
// frame, descriptor EXRs after each frame) runs in Blender's own render
// handlers, driven by the scene's Expressive settings saved in the .blend. The
// workers need the extension installed and enabled (docs/farms.md), except for
// scenes set up with "Set Up Expressive Compositing": their lines are node
// groups in the .blend, so stock workers and Flamenco's stock "Simple Blender
// Render" job type render them (or this one with check_extension off).

const JOB_TYPE = {
    label: "Expressive Render",
    description: "Render a frame range in chunks with Blender in background mode, for scenes "
        + "that use the Expressive Rendering extension (installed and enabled on every worker)",
    settings: [
        // Settings for artists to determine:
        { key: "frames", type: "string", required: true,
          eval: "f'{C.scene.frame_start}-{C.scene.frame_end}'",
          evalInfo: { showLinkButton: true, description: "Scene frame range" },
          description: "Frames to render. Examples: '47', '1-30', '3, 5-10, 47-327'" },
        { key: "chunk_size", type: "int32", default: 4, propargs: { min: 1, max: 1000 },
          visible: "submission",
          description: "Number of frames rendered by one task (one Blender process)" },
        { key: "resolution_percentage", type: "int32", default: 0, propargs: { min: 0, max: 1000 },
          visible: "submission",
          description: "Override the scene's resolution percentage (0 keeps the scene's)" },
        { key: "check_extension", type: "bool", default: true, visible: "submission",
          description: "Fail the task when the Expressive Rendering extension is not enabled "
              + "on the worker, instead of rendering without it. Turn it off for scenes set up "
              + "for the compositor (Set Up Expressive Compositing), which need no extension" },

        // render_output_root + add_path_components determine render_output_path.
        { key: "render_output_root", type: "string", subtype: "dir_path", required: true,
          visible: "submission",
          description: "Base folder of the render output; job-specific parts are appended to it" },
        { key: "add_path_components", type: "int32", required: true, default: 0,
          propargs: { min: 0, max: 32 }, visible: "submission",
          description: "Number of path components of the blend file's folder to use in the output path" },
        { key: "render_output_path", type: "string", subtype: "file_path", editable: false,
          eval: "str(Path(abspath(settings.render_output_root), last_n_dir_parts(settings.add_path_components), jobname, '{timestamp}', '######'))",
          description: "Final path of the rendered frames ('######' is the frame number)" },

        // Evaluated by the Blender add-on at submission:
        { key: "blendfile", type: "string", required: true, visible: "web",
          description: "Path of the blend file to render" },
        { key: "format", type: "string", required: true, visible: "web",
          eval: "C.scene.render.image_settings.file_format",
          description: "The scene's output file format (image formats only)" },
    ]
};

// Output formats that write one movie instead of one file per frame: a frame
// chunk cannot be rendered into them independently.
const videoFormats = ["FFMPEG", "AVI_RAW", "AVI_JPEG"];

// Stops Blender with this exit code when a --python-expr raises.
const PYTHON_EXIT_CODE = "1";

// Python run on the worker after the blend file is loaded, before rendering.
const CHECK_EXTENSION_EXPR = [
    "import bpy",
    "if not hasattr(bpy.types.Scene, 'expressive'):",
    "    raise RuntimeError('the Expressive Rendering extension is not enabled on this worker: "
        + "blender --command extension install-file -r user_default -e expressive_rendering-<version>.zip')",
].join("\n");

function compileJob(job) {
    print("Expressive Render job submitted");
    const settings = job.settings;

    if (videoFormats.indexOf(settings.format) >= 0) {
        throw `Expressive Render writes one image per frame; the scene's output format "${settings.format}" is a movie format: choose an image format (PNG, OpenEXR, ...)`;
    }
    if (!settings.chunk_size || settings.chunk_size < 1) {
        throw `chunk_size must be at least 1, got ${settings.chunk_size}`;
    }
    const percentage = settings.resolution_percentage || 0;
    if (percentage < 0) {
        throw `resolution_percentage must be 0 (keep the scene's) or positive, got ${percentage}`;
    }

    const renderOutput = renderOutputPath(job);
    // Show the path actually used when the job is inspected later.
    settings.render_output_path = renderOutput;

    for (const task of authorRenderTasks(settings, renderOutput, percentage)) {
        job.addTask(task);
    }
}

// Replace {timestamp} in the render output path.
function renderOutputPath(job) {
    const template = job.settings.render_output_path;
    if (!template) {
        throw "no render_output_path setting";
    }
    return template.replace(/{([^}]+)}/g, (match, group0) => {
        switch (group0) {
        case "timestamp":
            return formatTimestampLocal(job.created);
        default:
            return match;
        }
    });
}

// Python expressions (run in order, after the file is loaded) for these settings.
function pythonExpressions(settings, percentage) {
    const exprs = [];
    if (settings.check_extension) {
        exprs.push(CHECK_EXTENSION_EXPR);
    }
    if (percentage > 0) {
        exprs.push(`import bpy; bpy.context.scene.render.resolution_percentage = ${percentage}`);
    }
    return exprs;
}

function authorRenderTasks(settings, renderOutput, percentage) {
    const tasks = [];
    const exprs = pythonExpressions(settings, percentage);
    const pythonArgs = exprs.length ? ["--python-exit-code", PYTHON_EXIT_CODE] : [];
    for (const expr of exprs) {
        pythonArgs.push("--python-expr", expr);
    }

    // Chunks come in "regular" notation ("1-4", "7", "3-8,13"); Blender's
    // --render-frame takes the same list with ".." for ranges.
    const chunks = frameChunker(settings.frames, settings.chunk_size);
    for (const chunk of chunks) {
        const blenderFrames = chunk.replaceAll("-", "..");
        const task = author.Task(`render-${chunk}`, "blender");
        task.addCommand(author.Command("blender-render", {
            exe: "{blender}",
            exeArgs: "{blenderArgs}",
            // Headless whatever the Manager's blenderArgs variable holds.
            argsBefore: ["-b"],
            blendfile: settings.blendfile,
            // Blender reads its arguments in order: settings first, then render.
            args: pythonArgs.concat([
                "--render-output", renderOutput,
                "--render-frame", blenderFrames,
            ]),
        }));
        tasks.push(task);
    }
    return tasks;
}

"""`splatbake.bake`: runs `splatbake bake SCENE -o DIR --progress json [--resume]`.

Run from the UI (invoke) the operator is modal: a timer polls the baker's JSON progress lines
into the progress bar, the status bar and the panel, and Esc asks the baker to stop with SIGINT
(what Ctrl-C does in a terminal): it finishes the frame in hand and exits, finished frames stay
and `Resume` continues; Blender stays responsive meanwhile, and a second Esc kills the baker. Called from a script
(`bpy.ops.splatbake.bake()`, execute) it runs the same `BakeJob` to the end and blocks: that is
what background mode (`blender -b`, the bpy module) uses, since it has no event loop for modal
operators. The baker is started with an argument list, never through a shell, and its error
output is reported verbatim.
"""

import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time

import bpy

from . import export, prefs

# The last finished bake, for scripts and tests: returncode, stderr, progress events seen.
LAST_RESULT = {}
# How many progress lines the last scripted bake printed.
LAST_RESULT_PRINTED = {}
# The last simulate progress line of the bake in hand (scripts watch it, as the panel does).
LAST_SEEN = {}


class BakeJob:
    """One baker process with its stdout (progress) and stderr (errors) drained by threads."""

    def __init__(
        self, binary, scene_path, out_dir, resume=False, backend=None, usd_python=None, from_frame=None, keep_states=False
    ):
        self.args = [binary, "bake", scene_path, "-o", out_dir, "--progress", "json"]
        if backend:
            self.args += ["--backend", backend]
        if resume:
            self.args.append("--resume")
        if keep_states or from_frame is not None:
            self.args.append("--keep-states")
        if from_frame is not None:
            self.args += [FROM_FRAME_FLAG, str(int(from_frame))]
        env = dict(os.environ)
        if usd_python:
            env["SPLATBAKE_PYTHON"] = usd_python
        self.events = queue.Queue()
        self.stderr_lines = []
        self.warnings = []
        self.other_output = []
        self.last = None
        self.last_simulate = None
        self.cancelled_event = None
        self.count = 0
        self.cancelled = False
        self.proc = subprocess.Popen(
            self.args,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env=env,
            text=True,
            encoding="utf-8",
            errors="replace",
            bufsize=1,
        )
        self._threads = [
            threading.Thread(target=self._read_stdout, daemon=True),
            threading.Thread(target=self._read_stderr, daemon=True),
        ]
        for t in self._threads:
            t.start()

    def _read_stdout(self):
        for line in self.proc.stdout:
            line = line.strip()
            if not line:
                continue
            try:
                event = json.loads(line)
            except ValueError:
                event = None
            if isinstance(event, dict) and "stage" in event:
                if event.get("stage") == "cancelled":
                    self.cancelled_event = event
                    continue
                if event.get("stage") == "simulate" and event.get("message") == "cancelled":
                    # The baker closes its bar at done = total on a cancel; the frames finished
                    # are in the "cancelled" line that follows.
                    continue
                if event.get("stage") == "simulate":
                    self.last_simulate = event
                self.events.put(event)
            else:
                self.other_output.append(line)

    def _read_stderr(self):
        for line in self.proc.stderr:
            text, warning = in_words(line.rstrip("\n"))
            if text:
                self.stderr_lines.append(text)
            if warning:
                self.warnings.append(warning)

    def poll(self):
        """New progress events since the last call, and the exit code once the baker ended."""
        new = []
        while True:
            try:
                new.append(self.events.get_nowait())
            except queue.Empty:
                break
        if new:
            self.last = new[-1]
            self.count += len(new)
        code = self.proc.poll()
        if code is not None:
            for t in self._threads:
                t.join(timeout=5)
            # Lines that arrived between the last drain and the exit.
            while True:
                try:
                    e = self.events.get_nowait()
                except queue.Empty:
                    break
                self.last = e
                self.count += 1
                new.append(e)
        return new, code

    def wait(self, on_event=None, poll_s=0.05):
        while True:
            events, code = self.poll()
            if on_event:
                for e in events:
                    on_event(e)
            if code is not None:
                return code
            time.sleep(poll_s)

    def request_stop(self):
        """Asks the baker to stop as Ctrl-C would: it finishes the frame in hand, keeps its
        checkpoint and finished frames, and exits. Returns at once."""
        self.cancelled = True
        if self.proc.poll() is None:
            if os.name == "posix":
                self.proc.send_signal(signal.SIGINT)
            else:
                self.proc.terminate()

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()

    def cancel(self, grace_s=60.0):
        """`request_stop`, then waits for the exit (killing the baker after `grace_s`)."""
        self.request_stop()
        try:
            return self.proc.wait(timeout=grace_s)
        except subprocess.TimeoutExpired:
            self.kill()
            return self.proc.wait()

    @property
    def stderr(self):
        return "\n".join(self.stderr_lines).strip()


# `splatbake bake`'s option that re-simulates from a frame's checkpoint (the frames before it kept;
# the checkpoints are there when the bake ran with --keep-states). docs/scene.md.
FROM_FRAME_FLAG = "--from-frame"
# The baker's exit code after SIGINT/SIGTERM: finished frames kept, `--resume` continues.
CANCELLED_EXIT = 130


def in_words(line):
    """(text, warning) for one line the baker wrote to stderr. With `--progress json` its log
    records come as JSON objects ({"stage": "warning" | "info", "message": ...}); the user sees
    their message, never the JSON. `warning` is the message of a warning record, else None."""
    stripped = line.strip()
    if stripped.startswith("{"):
        try:
            record = json.loads(stripped)
        except ValueError:
            record = None
        if isinstance(record, dict) and "message" in record:
            message = str(record.get("message", "")).strip()
            if message.lower().startswith("warning: "):
                message = message[len("warning: ") :]
            if record.get("stage") == "warning":
                return f"warning: {message}", message
            return message, None
    return line, None


def progress_line(event):
    """`splatbake: frame 3/24 (14%), ETA 41 s` from a simulate progress event, for the terminal of
    a headless or scripted bake; None for other stages."""
    if event.get("stage") != "simulate":
        return None
    total = event.get("total") or 0
    done = event.get("done", 0)
    progress = event.get("progress", done)
    percent = 100.0 * float(progress) / total if total else 0.0
    frame = min(int(done) + 1, total) if done < total else total
    text = f"splatbake: frame {frame}/{total} ({percent:.0f}%)"
    eta = event.get("eta_s")
    if isinstance(eta, (int, float)) and done < total:
        text += f", ETA {eta:.0f} s"
    elif done >= total:
        text += ", done"
    return text


class ProgressPrinter:
    """Prints progress lines to stdout: every finished frame, and within a long frame at most
    every `every_s` seconds."""

    def __init__(self, every_s=10.0, out=None):
        self.every_s = every_s
        self.out = out
        self.last_done = None
        self.last_time = 0.0
        self.lines = 0

    def __call__(self, event):
        line = progress_line(event)
        if line is None:
            return
        now = time.monotonic()
        done = event.get("done", 0)
        if done == self.last_done and now - self.last_time < self.every_s:
            return
        self.last_done, self.last_time = done, now
        self.lines += 1
        print(line, file=self.out or sys.stdout, flush=True)


def describe(event):
    """The panel's words for one progress line: `frame 3/24 (14%), ETA 41 s` while simulating,
    `write 1/2: message` for the other stages."""
    line = progress_line(event)
    if line:
        return line[len("splatbake: ") :]
    stage = event.get("stage", "")
    done, total = event.get("done", 0), event.get("total", 0)
    text = f"{stage} {done}/{total}"
    eta = event.get("eta_s")
    if isinstance(eta, (int, float)):
        text += f", ETA {eta:.0f} s"
    msg = event.get("message")
    if msg:
        text += f": {msg}"
    return text


def fraction(event):
    total = event.get("total") or 0
    done = event.get("progress", event.get("done", 0))
    return min(1.0, max(0.0, float(done) / total)) if total else 0.0


def os_words(e):
    """An OSError in words ("permission denied"), without the errno and path Python adds."""
    return (e.strerror or str(e)).lower() if isinstance(e, OSError) else str(e)


def start_job(context, resume, from_frame=None):
    """Exports the scene (unless resuming an existing one or rebaking from a frame) and starts the
    baker. Every failure is a RuntimeError that names the setting to change: the binary, the USD
    Python, the bake folder. `from_frame` is a scene frame; the baker counts from the first."""
    out_dir = export.check_bake_dir(context)
    binary = prefs.check_binary(context)
    python = prefs.check_usd_python(context)
    st = context.scene.splatbake
    path = export.scene_path(context)
    warnings = []
    cache_frame = None
    if from_frame is not None:
        scene = context.scene
        if not scene.frame_start <= from_frame < scene.frame_end:
            raise RuntimeError(
                f"'Rebake from frame' {from_frame} is outside the frames a rebake can start from, "
                f"{scene.frame_start}..{scene.frame_end - 1} (the scene's range less its last frame)"
            )
        if not os.path.isfile(path):
            raise RuntimeError(f"nothing to rebake in the bake folder {out_dir}: bake it once first")
        cache_frame = from_frame - scene.frame_start
    if not (resume and os.path.isfile(path)):
        try:
            path, warnings = export.write_scene(context)
        except OSError as e:
            raise RuntimeError(
                f"cannot write the bake folder {out_dir} ({os_words(e)}): choose a writable 'Bake folder' "
                "in the splatbake panel (3D view sidebar > splatbake > Bake)"
            ) from e
    try:
        job = BakeJob(
            binary,
            path,
            out_dir,
            resume=resume,
            backend=st.backend,
            usd_python=python,
            from_frame=cache_frame,
            keep_states=st.keep_states,
        )
    except OSError as e:
        raise RuntimeError(
            f"cannot run the splatbake binary at {binary} ({os_words(e)}): set it in {prefs.WHERE_PREFS}"
        ) from e
    return job, warnings


def hide_sources(scene):
    """After a successful bake the sources stop rendering: the imported splats stand in for them.
    Returns the names hidden."""
    hidden = []
    for obj in scene.objects:
        if obj.splatbake.role == "SOURCE" and not obj.hide_render:
            obj.hide_render = True
            hidden.append(obj.name)
    return hidden


def _frames_done(job):
    """(frames finished, frames in the bake) from the last simulate progress line."""
    last = job.last_simulate or {}
    if not last:
        return None, None
    total = int(last.get("total", 0))
    if job.cancelled_event and isinstance(job.cancelled_event.get("frame"), int):
        return min(int(job.cancelled_event["frame"]), total), total
    return int(last.get("done", 0)), total


def failure_words(job, code):
    """What went wrong, in the baker's own words (its JSON log records turned into sentences):
    the error it printed, else its exit code."""
    lines = [l for l in job.stderr_lines if l.strip() and not l.startswith("warning: ")]
    errors = [l for l in lines if l.lower().startswith("error")]
    message = "\n".join(errors or lines[-3:]).strip()
    return message or f"splatbake exited with code {code} and printed no error"


def _finish(op, context, job, code):
    st = context.scene.splatbake
    done, total = _frames_done(job)
    LAST_RESULT.clear()
    LAST_RESULT.update(
        returncode=code,
        stderr=job.stderr,
        warnings=list(job.warnings),
        events=job.count,
        last=job.last,
        cancelled=job.cancelled,
        args=list(job.args),
        output=list(job.other_output),
        frames_done=done,
    )
    for w in job.warnings:
        op.report({"WARNING"}, w)
    if job.cancelled or code == CANCELLED_EXIT:
        job.cancelled = True
        LAST_RESULT["cancelled"] = True
        kept = f"{done} of {total} frames kept" if total else "finished frames kept"
        st.status = f"Cancelled: {kept}; Resume continues the bake"
        st.progress = done / total if total else 0.0
        op.report({"WARNING"}, st.status)
        return {"CANCELLED"}
    if code != 0:
        message = failure_words(job, code)
        st.status = message.splitlines()[-1]
        st.progress = 0.0
        op.report({"ERROR"}, message)
        return {"CANCELLED"}
    st.progress = 1.0
    st.status = f"Baked into {export.bake_dir(context)}"
    hide_sources(context.scene)
    op.report({"INFO"}, st.status)
    return {"FINISHED"}


class SPLATBAKE_OT_bake(bpy.types.Operator):
    """Export the scene and bake it with splatbake in the background (Esc cancels)"""

    bl_idname = "splatbake.bake"
    bl_label = "Bake"
    bl_options = {"REGISTER"}

    resume: bpy.props.BoolProperty(name="Resume", default=False, description="Continue an interrupted bake")
    import_after: bpy.props.BoolProperty(name="Import when done", default=False)
    rebake_from: bpy.props.BoolProperty(
        name="Rebake from frame",
        default=False,
        description="Re-simulate from the scene setting 'Rebake from frame' (its checkpoint), keeping earlier frames",
    )

    _timer = None
    _job = None

    def _start(self, context):
        try:
            from_frame = context.scene.splatbake.from_frame if self.rebake_from else None
            job, warnings = start_job(context, self.resume, from_frame)
        except (export.ExportError, RuntimeError) as e:
            context.scene.splatbake.status = str(e)
            context.scene.splatbake.progress = 0.0
            self.report({"ERROR"}, str(e))
            return None
        except OSError as e:
            message = f"cannot start the bake in {export.bake_dir(context)}: {os_words(e)}"
            context.scene.splatbake.status = message
            context.scene.splatbake.progress = 0.0
            self.report({"ERROR"}, message)
            return None
        for w in warnings:
            self.report({"WARNING"}, w)
        context.scene.splatbake.status = "Starting the baker"
        context.scene.splatbake.progress = 0.0
        return job

    def _show(self, context, event):
        st = context.scene.splatbake
        st.status = describe(event)
        st.progress = fraction(event)

    def _import(self, context):
        if self.import_after:
            bpy.ops.splatbake.import_cache(directory=export.bake_dir(context))

    def execute(self, context):
        job = self._start(context)
        if job is None:
            return {"CANCELLED"}
        printer = ProgressPrinter()

        def on_event(e):
            if e.get("stage") == "simulate":
                LAST_SEEN.clear()
                LAST_SEEN.update(e)
            self._show(context, e)
            printer(e)

        try:
            code = job.wait(on_event=on_event)
        except KeyboardInterrupt:
            # Ctrl-C in the terminal reached the baker too (same process group); ask again in
            # case it did not, and wait for it to finish the frame in hand.
            print("splatbake: cancelling: finishing the frame in hand (Ctrl-C again kills the baker)", flush=True)
            try:
                code = job.cancel()
            except KeyboardInterrupt:
                job.kill()
                code = job.proc.wait()
            job.poll()
        LAST_RESULT_PRINTED["lines"] = printer.lines
        result = _finish(self, context, job, code)
        if result == {"FINISHED"}:
            self._import(context)
        return result

    def invoke(self, context, event):
        job = self._start(context)
        if job is None:
            return {"CANCELLED"}
        self._job = job
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.1, window=context.window)
        wm.progress_begin(0.0, 1.0)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _end_ui(self, context):
        wm = context.window_manager
        if self._timer:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        if context.workspace:
            context.workspace.status_text_set(None)
        for area in context.screen.areas if context.screen else []:
            area.tag_redraw()

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC" and event.value == "PRESS":
            if job.cancelled:  # a second Esc: stop waiting for the frame in hand
                job.kill()
            else:
                job.request_stop()
                context.scene.splatbake.status = "Stopping after the current frame (Esc again kills the baker)"
                if context.workspace:
                    context.workspace.status_text_set(f"splatbake: {context.scene.splatbake.status}")
            return {"RUNNING_MODAL"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        events, code = job.poll()
        if events:
            self._show(context, events[-1])
            context.window_manager.progress_update(fraction(events[-1]))
            if context.workspace:
                context.workspace.status_text_set(f"splatbake: {describe(events[-1])} (Esc cancels)")
            for area in context.screen.areas if context.screen else []:
                if area.type == "VIEW_3D":
                    area.tag_redraw()
        if code is None:
            return {"RUNNING_MODAL"}
        self._end_ui(context)
        result = _finish(self, context, job, code)
        if result == {"FINISHED"}:
            self._import(context)
        return result

    def cancel(self, context):
        # Blender is closing or the operator was aborted: never leave a baker running.
        if self._job is not None:
            self._job.cancel()
        self._end_ui(context)


def slump_words(s):
    """One entry of `plan --json`'s `slumping` list as a sentence."""
    return (
        f"{s.get('object')} ({float(s.get('height_m', 0.0)):.2f} m tall) would slump under its own weight: "
        f"material {s.get('material')} (E {float(s.get('youngs', 0.0)):g} Pa) sags by rho g h / E = "
        f"{float(s.get('strain', 0.0)):.2f}; E of at least {float(s.get('holding_youngs', 0.0)):.3g} Pa holds it"
    )


def plan_warnings(binary, scene_path):
    """What `splatbake plan --json` warns about the exported scene, in words: objects that would
    slump and sources that cannot be filled. A RuntimeError with the baker's error when it refuses."""
    run = subprocess.run([binary, "plan", scene_path, "--json"], capture_output=True, text=True)
    if run.returncode != 0:
        lines = [in_words(line)[0] for line in run.stderr.splitlines() if line.strip()]
        raise RuntimeError("\n".join(l for l in lines if l.startswith("error")) or "\n".join(lines[-3:]))
    try:
        doc = json.loads(run.stdout)
    except ValueError as e:
        raise RuntimeError(f"splatbake plan printed no JSON plan ({e})") from None
    out = [slump_words(s) for s in doc.get("slumping") or []]
    for w in doc.get("source_warnings") or []:
        out.append(str(w.get("message", w)) if isinstance(w, dict) else str(w))
    return out


class SPLATBAKE_OT_check_scene(bpy.types.Operator):
    """Export the scene and ask the baker what it thinks of it: objects that would slump under their
    own weight, sources that cannot be filled"""

    bl_idname = "splatbake.check_scene"
    bl_label = "Check scene"
    bl_options = {"REGISTER"}

    def execute(self, context):
        st = context.scene.splatbake
        try:
            export.check_bake_dir(context)
            binary = prefs.check_binary(context)
            path, warnings = export.write_scene(context)
            planned = plan_warnings(binary, path)
            # The baker's slump test is the add-on's own, measured on the seeded particles: its
            # sentence replaces the add-on's for the same object.
            slumped = {w.split(" (", 1)[0] for w in planned if "would slump" in w}
            warnings = [w for w in warnings if not ("would slump" in w and w.split(" (", 1)[0] in slumped)]
            warnings = list(dict.fromkeys(warnings + planned))
        except (export.ExportError, RuntimeError, OSError) as e:
            st.status = os_words(e) if isinstance(e, OSError) else str(e)
            st.progress = 0.0
            self.report({"ERROR"}, st.status)
            return {"CANCELLED"}
        LAST_RESULT.clear()
        LAST_RESULT.update(check_warnings=warnings)
        for w in warnings:
            self.report({"WARNING"}, w)
        st.status = f"Checked: {len(warnings)} warning(s)" + (f"; {warnings[0]}" if warnings else ", ready to bake")
        st.progress = 0.0
        return {"FINISHED"}


classes = (SPLATBAKE_OT_bake, SPLATBAKE_OT_check_scene)

#!/usr/bin/env python3
"""Pick and place, as in the paper's Fig. 12, through the console's REST API only.

The arm hangs off a wall and bends down toward a table. The script

1. looks down at the table and calibrates the image Jacobian around that pose;
2. servos the tip camera onto the place mat and remembers the pressures of that pose
   (once the box hangs from the cup it hides whatever lies under it, so the place pose is
   found first, while the camera can still see the mat);
3. looks down again, finds the box, and servos onto it: centred in the image, the lid is on
   the cup's axis. It then approaches: with the vacuum on and the lid held centred, it softens
   the backbone step by step, so that the arm sags onto the lid, until the cup seals (the cup
   seals only close to a face and nearly square to it). If it does not, it backs off and
   tries again in finer steps;
4. raises the backbone pressure: the stiffer backbone bends less and lifts the box;
5. swings to the place pose and releases the box a few centimetres above the mat (the
   stiffer backbone holds the load higher than the pose was found at; that lift is the margin
   that the box's weight would otherwise take away);
6. checks that the box rests on the mat: from the simulator's ground truth where the backend
   offers it (`/api/sim/objects`), and otherwise from the camera, looking down again: the box's
   lid must lie within the mat as step 1 saw it from the same pose.

Usage: SOFTARM_TOKEN=... examples/pick_and_place.py [--url http://127.0.0.1:8080]

It needs nothing beyond the Python standard library. It exits 0 when the box ends on the
place marker, 1 when the task fails, and 2 on a usage or connection error.
"""

import argparse
import json
import math
import os
import sys
import time
import urllib.error
import urllib.request


class TaskFailed(Exception):
    """The robot did not do what the step needed."""


class Console:
    """A thin client for the softarm REST API."""

    def __init__(self, url, token, timeout_s=60.0):
        self.url = url.rstrip("/")
        self.token = token
        self.timeout_s = timeout_s
        # The control lease while this script holds it: every request presents it, which
        # also keeps it from lapsing.
        self.lease = None

    def call(self, method, path, body=None, timeout_s=None):
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(self.url + path, data=data, method=method)
        request.add_header("Authorization", "Bearer " + self.token)
        if self.lease:
            request.add_header("X-Softarm-Lease", self.lease)
        if data is not None:
            request.add_header("Content-Type", "application/json")
        try:
            with urllib.request.urlopen(request, timeout=timeout_s or self.timeout_s) as response:
                text = response.read().decode()
        except urllib.error.HTTPError as e:
            detail = e.read().decode(errors="replace")
            try:
                detail = json.loads(detail)["error"]["message"]
            except (ValueError, KeyError, TypeError):
                pass
            raise TaskFailed(f"{method} {path} answered {e.code}: {detail}") from None
        return json.loads(text) if text else None

    def state(self):
        return self.call("GET", "/api/state")

    def take_control(self, client, force=False):
        """Takes the control lease: other clients' commands are refused until it is given back."""
        self.lease = self.call("POST", "/api/control", {"client": client, "force": force})["lease"]

    def release_control(self):
        if self.lease:
            try:
                self.call("DELETE", "/api/control")
            finally:
                self.lease = None

    def objects(self):
        return {o["name"]: o for o in self.call("GET", "/api/sim/objects")}

    def simulated(self):
        """Whether the backend offers the simulator's ground truth."""
        try:
            self.call("GET", "/api/sim/objects")
            return True
        except TaskFailed as e:
            if "answered 404" in str(e):
                return False
            raise

    def set_pressures(self, spam_pa=None, backbone_pa=None):
        body = {}
        if spam_pa is not None:
            body["spam_pa"] = list(spam_pa)
        if backbone_pa is not None:
            body["backbone_pa"] = backbone_pa
        self.call("PUT", "/api/setpoints", body)

    def wait_still(self, tolerance_pa=400.0, still_s=1.5, timeout_s=15.0):
        """Waits for the pressures to reach their setpoints, then for the arm to stop swinging."""
        deadline = time.monotonic() + timeout_s
        while True:
            s = self.state()
            if s["mode"] in ("estop", "fault"):
                raise TaskFailed(f"the robot is in {s['mode']}: {s['faults']}")
            measured = [s["pressure_pa"]["backbone"], *s["pressure_pa"]["spam"]]
            wanted = [s["setpoint_pa"]["backbone"], *s["setpoint_pa"]["spam"]]
            if all(abs(m - w) < tolerance_pa for m, w in zip(measured, wanted)):
                break
            if time.monotonic() > deadline:
                raise TaskFailed(f"pressures {measured} did not reach {wanted} in {timeout_s} s")
            time.sleep(0.05)
        # The arm's first bending mode is slow and lightly damped: let it ring down.
        time.sleep(still_s)

    def find(self, label):
        """The largest feature of that colour in the newest frame."""
        features = [f for f in self.call("GET", "/api/features") if f["label"] == label]
        if not features:
            raise TaskFailed(f"no {label} feature in view")
        return max(features, key=lambda f: f["size_px"])

    def seen(self, label):
        """The largest feature of that colour in the newest frame, or None."""
        features = [f for f in self.call("GET", "/api/features") if f["label"] == label]
        return max(features, key=lambda f: f["size_px"]) if features else None

    def servo_onto(self, label, wait_s, accept_px):
        f = self.find(label)
        print(f"  {label} feature at ({f['u']:.0f}, {f['v']:.0f}), {f['size_px']:.0f} px")
        result = self.call("POST", f"/api/target?wait_s={wait_s}", {"u": f["u"], "v": f["v"]}, timeout_s=wait_s + 30)
        error = result.get("error_px") or [math.inf, math.inf]
        if result["outcome"] == "timeout" and math.hypot(*error) <= accept_px:
            # A jittery image (a compressed stream) can keep the servo from holding its settle
            # band for long enough, while the tip is where it should be.
            print(f"  within {math.hypot(*error):.1f} px after {result['elapsed_s']:.2f} s without settling: close enough")
        elif result["outcome"] != "settled":
            raise TaskFailed(f"servoing onto the {label} feature ended {result['outcome']} (error {result['error_px']} px)")
        else:
            print(f"  settled in {result['elapsed_s']:.2f} s, error {error[0]:+.1f}, {error[1]:+.1f} px")
        self.call("DELETE", "/api/target")
        return self.state()["setpoint_pa"]["spam"]

    def snapshot(self, directory, name):
        """Saves the tip camera's newest frame as DIRECTORY/NAME.jpg (when a directory is given)."""
        if not directory:
            return
        request = urllib.request.Request(self.url + "/api/camera.jpg")
        request.add_header("Authorization", "Bearer " + self.token)
        with urllib.request.urlopen(request, timeout=self.timeout_s) as response:
            data = response.read()
        os.makedirs(directory, exist_ok=True)
        with open(os.path.join(directory, name + ".jpg"), "wb") as f:
            f.write(data)

    def set_vacuum(self, on):
        self.call("PUT", "/api/gripper", {"vacuum": on})

    def wait_holding(self, holding, timeout_s):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.state()["gripper"]["holding"] == holding:
                return True
            time.sleep(0.05)
        return False


MAX_REACQUIRE = 2
# How many times an approach puts the servo back on the lid when its tracker holds something else.
MAX_RETARGET = 3
"""How many times one approach finds the lid again after the tracker lost it."""


def reacquire(console, label):
    """The lid in the newest frame when the tracker has lost it, or None when it is out of view
    or fills it (too close to track: the approach is over)."""
    try:
        lid = console.find(label)
    except TaskFailed:
        return None
    view = console.state()["camera"]
    return lid if lid["size_px"] < 0.4 * min(view["width"], view["height"]) else None


def tracker_left(console, label):
    """The lid when the servo's tracker holds something else: the largest feature of the lid's
    colour lies outside the tracker's box. None while the tracker is on it, or when either is
    not in view (a blurred swing can drag a template tracker onto the table's edge, and the
    servo then centres the edge, not the lid)."""
    box = console.state()["servo"].get("box_px")
    lid = reacquire(console, label)
    if box is None or lid is None:
        return None
    x, y, w, h = box
    return None if x <= lid["u"] <= x + w and y <= lid["v"] <= y + h else lid


def seal(console, args, working_backbone, truth):
    """Approach the box's lid until the cup seals on it; back off and retry if it does not.

    The cup seals only a few millimetres from a face and nearly square to it, and the arm is
    too stiff at the working backbone pressure to bend that far down. So the approach softens
    the backbone step by step while the servo holds the lid at the image centre (on the cup's
    axis): the softer arm bends further and sags, and the cup comes down onto the lid, steeper
    at each step. The gripper's vacuum switch says when the cup holds. A lid the tracker loses
    while it is still in view is found again in the newest frame (twice at most). A miss (no
    seal down to the softest backbone, or the lid lost for good) backs off to the look pose and
    tries again in finer, slower steps.
    """
    for attempt in range(1, args.attempts + 1):
        console.set_pressures(spam_pa=args.look_pa, backbone_pa=working_backbone)
        console.wait_still()
        backbone = min(args.approach_from_pa, working_backbone)
        console.set_pressures(backbone_pa=backbone)
        console.wait_still()
        lid = console.find(args.box_color)
        print(f"  attempt {attempt}: {args.box_color} lid at ({lid['u']:.0f}, {lid['v']:.0f}), {lid['size_px']:.0f} px; backbone {backbone:.0f} Pa")
        console.call("POST", "/api/target", {"u": lid["u"], "v": lid["v"]})
        console.set_vacuum(True)
        step = args.approach_step_pa / attempt
        dwell = args.approach_dwell_s * attempt
        lost = False
        reacquired = retargeted = 0
        while True:
            if console.wait_holding(True, dwell):
                console.call("DELETE", "/api/target")
                console.snapshot(args.snapshots, "a-contact")
                print(f"  attempt {attempt}: sealed at backbone {backbone:.0f} Pa")
                return
            s = console.state()
            lost_now = s["servo"]["state"] == "lost"
            if s["gripper"]["holding"] is None and (lost_now or backbone <= args.approach_backbone_pa):
                # A rig without a vacuum sensor cannot say whether the cup sealed. The lid
                # filling the view (the tracker loses it a few centimetres away) or the
                # softest backbone is as close as the approach gets: trust it, and let the
                # camera judge the result at the end.
                console.call("DELETE", "/api/target")
                console.snapshot(args.snapshots, "a-contact")
                why = "the lid filled the view" if lost_now else f"backbone down to {backbone:.0f} Pa"
                print(f"  no vacuum sensor on this rig: {why}, trusting the approach")
                return
            if lost_now:
                # A fast swing can blur the lid out of the tracker's hold while it is still in
                # view: find it again, and carry on from the same backbone.
                lid = reacquire(console, args.box_color) if reacquired < MAX_REACQUIRE else None
                if lid is None:
                    lost = True
                    break
                reacquired += 1
                print(f"  attempt {attempt}: the tracker lost the lid; found it again at ({lid['u']:.0f}, {lid['v']:.0f})")
                console.call("POST", "/api/target", {"u": lid["u"], "v": lid["v"]})
                continue
            moved_to = tracker_left(console, args.box_color) if retargeted < MAX_RETARGET else None
            if moved_to is not None:
                retargeted += 1
                print(f"  attempt {attempt}: the tracker left the lid; back onto it at ({moved_to['u']:.0f}, {moved_to['v']:.0f})")
                console.call("POST", "/api/target", {"u": moved_to["u"], "v": moved_to["v"]})
                continue
            if backbone <= args.approach_backbone_pa:
                break
            backbone = max(args.approach_backbone_pa, backbone - step)
            console.set_pressures(backbone_pa=backbone)
        # Where the servo and the camera say the lid is, before the servo lets go.
        tracked, lid = console.state()["servo"].get("box_px"), console.seen(args.box_color)
        console.call("DELETE", "/api/target")
        console.set_vacuum(False)
        where = ""
        if truth:
            objects = console.objects()
            box = next(o for o in objects.values() if o["kind"] == "box")
            where = f" (cup at {fmt(objects['cup']['position_m'])}, lid at {fmt(box['position_m'])})"
        if tracked is not None and lid is not None:
            where += f"; the tracker at ({tracked[0] + tracked[2] / 2:.0f}, {tracked[1] + tracked[3] / 2:.0f}), the lid at ({lid['u']:.0f}, {lid['v']:.0f})"
        why = "the tracker lost the lid" if lost else f"no seal down to backbone {backbone:.0f} Pa"
        print(f"  attempt {attempt}: {why}{where}; backing off")
    raise TaskFailed(f"the cup did not seal on the box in {args.attempts} attempts")


def find_look_pose(console, args, working_backbone):
    """The pose that looks down at the table, found by the camera: sPAM 1 fills in steps from
    the rest (the other two at the servo's floor), and the pose kept is the one that holds the
    box and the mat nearest the image's centre (the farther of the two). A feature counts when
    it is at least half the largest of its colour in the scan: that tells the table's box and
    mat from the wall's targets of the same colours, two metres off. Nothing here is fixed in
    pascals but the step: a stronger or weaker sPAM, or a table elsewhere, moves the pose."""
    s = console.state()
    floor = console.call("GET", "/api/settings")["servo"]["min_pressure_pa"]
    centre = (s["camera"]["width"] / 2.0, s["camera"]["height"] / 2.0)
    off = lambda f: math.hypot(f["u"] - centre[0], f["v"] - centre[1])
    scan = []
    p1 = floor
    while p1 <= args.look_limit_pa:
        pose = [p1, floor, floor]
        console.set_pressures(spam_pa=pose, backbone_pa=working_backbone)
        console.wait_still(still_s=args.look_still_s)
        box, mat = console.seen(args.box_color), console.seen(args.place_color)
        scan.append((pose, box, mat))
        if len(scan) > 1 and (box is None or mat is None) and all(b and m for _, b, m in scan[-3:-1]):
            break  # the table is leaving the view
        p1 += args.look_step_pa
    largest = lambda k: max((row[k]["size_px"] for row in scan if row[k]), default=0.0)
    big_box, big_mat = largest(1), largest(2)
    candidates = [
        (max(off(box), off(mat)), pose)
        for pose, box, mat in scan
        if box and mat and box["size_px"] >= 0.5 * big_box and mat["size_px"] >= 0.5 * big_mat
    ]
    for k, label in ((1, args.box_color), (2, args.place_color)):
        if not any(row[k] for row in scan):
            raise TaskFailed(f"no {label} feature in view at any pose up to sPAM 1 at {args.look_limit_pa:.0f} Pa")
    if not candidates:
        raise TaskFailed(f"no pose up to sPAM 1 at {args.look_limit_pa:.0f} Pa sees both the {args.box_color} box and the {args.place_color} mat")
    worst, pose = min(candidates)
    print(f"  the table is in view with sPAM 1 at {pose[0]:.0f} Pa (box and mat within {worst:.0f} px of the centre)")
    print(f"  look pose: --look-pa {','.join(f'{p:.0f}' for p in pose)} (pass it to skip this search next time)")
    return pose


def parse_triple(text):
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not three comma-separated numbers") from None
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"{text!r} is not three comma-separated numbers")
    return values


def pick_and_place(console, args):
    s = console.state()
    if s["mode"] in ("estop", "fault"):
        raise TaskFailed(f"the robot is in {s['mode']}; reset it first")
    deadline = time.monotonic() + 60.0
    while console.state()["servo"].get("calibrating") and time.monotonic() < deadline:
        time.sleep(0.2)  # the console's start-up calibration
    truth = console.simulated()
    if truth:
        objects = console.objects()
        box = next((o for o in objects.values() if o["kind"] == "box"), None)
        mat = objects.get(args.place) or next((o for o in objects.values() if o["kind"] == "marker"), None)
        if box is None or mat is None:
            raise TaskFailed("the scene needs a box and a place marker")
        print(f"moving {box['name']} from {fmt(box['position_m'])} to {mat['name']} at {fmt(mat['position_m'])}")
    else:
        print("no simulator ground truth on this backend: the camera judges the result")

    working_backbone = args.backbone_pa if args.backbone_pa is not None else s["setpoint_pa"]["backbone"]
    if s["gripper"]["holding"] or s["gripper"]["vacuum"]:
        console.set_vacuum(False)

    print("1. look down at the table, find the box and the mat, and calibrate there")
    if args.look_pa is None:
        args.look_pa = find_look_pose(console, args, working_backbone)
    console.set_pressures(spam_pa=args.look_pa, backbone_pa=working_backbone)
    console.wait_still()
    seen = {}
    for label in (args.box_color, args.place_color):
        f = seen[label] = console.find(label)
        print(f"  {label} feature at ({f['u']:.0f}, {f['v']:.0f}), {f['size_px']:.0f} px")
    console.call("POST", "/api/calibrate", {"around_pa": args.look_pa}, timeout_s=120)

    print("2. servo onto the place mat, and remember that pose")
    place_pa = console.servo_onto(args.place_color, args.wait_s, args.accept_px)
    print(f"  place pose: sPAMs at {fmt(place_pa, 0)} Pa")

    print("3. look down again, servo onto the box, approach it and seal")
    seal(console, args, working_backbone, truth)
    lifted_from = console.objects()[box["name"]]["position_m"] if truth else None

    print(f"4. lift: backbone to {args.lift_pa:.0f} Pa")
    console.set_pressures(backbone_pa=args.lift_pa)
    console.wait_still()
    console.snapshot(args.snapshots, "b-lifted")
    if truth:
        lifted = console.objects()[box["name"]]["position_m"]
        print(f"  the box rose {100 * (lifted[2] - lifted_from[2]):.1f} cm")
        if lifted[2] - lifted_from[2] < 0.01:
            raise TaskFailed("raising the backbone did not lift the box")

    print("5. swing to the place pose and release")
    console.set_pressures(spam_pa=place_pa)
    console.wait_still()
    if console.state()["gripper"]["holding"] is False:
        raise TaskFailed("the box was dropped on the way")
    # The stiffer backbone holds the box a few cm above the mat: let it drop.
    console.set_vacuum(False)
    console.wait_holding(False, 2.0)
    time.sleep(1.0)  # let it fall and come to rest
    console.snapshot(args.snapshots, "c-released")

    print("6. check where the box is, and look down again")
    console.set_pressures(spam_pa=args.look_pa, backbone_pa=working_backbone)
    if not truth:
        return judge_by_camera(console, args, seen[args.place_color])
    placed = console.objects()[box["name"]]["position_m"]
    target = mat["position_m"]
    off = math.hypot(placed[0] - target[0], placed[1] - target[1])
    # Resting on the mat: its top is one box height above the mat.
    height = box["position_m"][2] - support_under(objects, box["position_m"])
    rests = abs(placed[2] - height - target[2]) < 0.005
    print(f"  the box is at {fmt(placed)}: {100 * off:.1f} cm from the mat's centre, {'resting on' if rests else 'not on'} its surface")
    if off > args.tolerance_m or not rests:
        raise TaskFailed(f"the box missed the place marker ({100 * off:.1f} cm off, tolerance {100 * args.tolerance_m:.1f} cm)")
    return f"{100 * off:.1f} cm from its centre"


def judge_by_camera(console, args, mat):
    """Back at the look pose: the box's lid must lie within the mat as step 1 saw it there.

    Once the box is on it, the mat's visible green is what the box leaves uncovered, and its
    centroid is pushed away from the box: a biased measure of where the mat is. The mat seen
    whole from the same pose before the pick is not (the view repeats to a few pixels).
    """
    console.wait_still()
    console.snapshot(args.snapshots, "d-checked")
    lid = console.find(args.box_color)
    greens = [f for f in console.call("GET", "/api/features") if f["label"] == args.place_color]
    if not any(math.hypot(f["u"] - lid["u"], f["v"] - lid["v"]) < mat["size_px"] for f in greens):
        raise TaskFailed(f"no {args.place_color} mat around the lid after the release (greens: {greens})")
    off_px = math.hypot(lid["u"] - mat["u"], lid["v"] - mat["v"])
    allowed = 0.5 * mat["size_px"]
    print(f"  in the image the lid is {off_px:.0f} px from where the mat's centre was (the mat is {mat['size_px']:.0f} px across)")
    if off_px > allowed:
        raise TaskFailed(f"the box's lid is not on the mat in the image ({off_px:.0f} px off, at most {allowed:.0f})")
    return f"{off_px:.0f} px from its centre in the image"


def support_under(objects, top):
    """The height of the highest table top below a point (the floor is at 0)."""
    tops = [o["position_m"][2] for o in objects.values() if o["kind"] == "table" and o["position_m"][2] < top[2]]
    return max(tops, default=0.0)


def fmt(values, digits=3):
    return "(" + ", ".join(f"{v:.{digits}f}" for v in values) + ")"


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", default="http://127.0.0.1:8080", help="the console's address")
    parser.add_argument("--look-pa", type=parse_triple, help="sPAM pressures P1,P2,P3 (Pa) that look down at the table (default: found by the camera)")
    parser.add_argument("--look-step-pa", type=float, default=1000.0, help="how far sPAM 1 fills per step while the camera looks for the table, Pa")
    parser.add_argument("--look-limit-pa", type=float, default=25000.0, help="the most sPAM 1 fills while the camera looks for the table, Pa")
    parser.add_argument("--look-still-s", type=float, default=0.8, help="how long each look step lets the arm ring down, s")
    parser.add_argument("--backbone-pa", type=float, help="working backbone pressure, Pa (default: the current setpoint)")
    parser.add_argument("--lift-pa", type=float, default=26000.0, help="backbone pressure that lifts the box, Pa")
    parser.add_argument("--approach-from-pa", type=float, default=7000.0, help="the backbone pressure the approach starts from, Pa")
    parser.add_argument("--approach-backbone-pa", type=float, default=5000.0, help="the softest backbone the approach goes down to, Pa (a 50 g load buckles it below about 4.6 kPa)")
    parser.add_argument("--approach-step-pa", type=float, default=500.0, help="how much the backbone softens per approach step, Pa")
    parser.add_argument("--approach-dwell-s", type=float, default=1.0, help="how long each approach step waits for the seal, s")
    parser.add_argument("--attempts", type=int, default=3, help="approaches before giving up")
    parser.add_argument("--box-color", default="red", help="the box's colour label in /api/features")
    parser.add_argument("--place-color", default="green", help="the place mat's colour label in /api/features")
    parser.add_argument("--place", default="place", help="the place marker's name in /api/sim/objects")
    parser.add_argument("--wait-s", type=float, default=20.0, help="how long one servo move may take, s")
    parser.add_argument("--accept-px", type=float, default=4.0, help="a move that runs out of time this close to the target still counts, px")
    parser.add_argument("--tolerance-m", type=float, default=0.04, help="how far from the mat's centre the box may land, m (the default mat is 12 cm wide)")
    parser.add_argument("--force-control", action="store_true", help="take control even from another client that holds it")
    parser.add_argument("--snapshots", metavar="DIR", help="save the tip camera's view at contact, lift and release (paper Fig. 12 a-c), and at the final check, as JPEGs here")
    args = parser.parse_args()
    if args.attempts < 1:
        parser.error("--attempts must be at least 1")
    token = os.environ.get("SOFTARM_TOKEN", "").strip()
    if not token:
        print("pick_and_place: set SOFTARM_TOKEN to the console's API token", file=sys.stderr)
        return 2
    console = Console(args.url, token)
    try:
        console.call("GET", "/api/state")
    except (urllib.error.URLError, OSError, TaskFailed) as e:
        print(f"pick_and_place: cannot reach the console at {args.url}: {e}", file=sys.stderr)
        return 2
    try:
        console.take_control("pick_and_place.py", force=args.force_control)
        print("control: taken as pick_and_place.py (other clients' commands are refused until it is given back)")
    except TaskFailed as e:
        print(f"pick_and_place: cannot take control: {e} (--force-control takes it anyway)", file=sys.stderr)
        return 1
    started = time.monotonic()
    try:
        where = pick_and_place(console, args)
    except TaskFailed as e:
        print(f"pick_and_place: FAILED: {e}", file=sys.stderr)
        try:
            console.call("DELETE", "/api/target")
        except (TaskFailed, OSError):
            pass
        return 1
    except (urllib.error.URLError, OSError) as e:
        print(f"pick_and_place: lost the console: {e}", file=sys.stderr)
        return 2
    finally:
        try:
            console.release_control()
        except (TaskFailed, urllib.error.URLError, OSError):
            pass  # the lease lapses on its own
    print(f"done in {time.monotonic() - started:.1f} s: the box is on the place marker, {where}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Named simulation scenarios (cameras, LED layouts, trajectories) and their realisation.

World frame: z up, floor at z = 0. Every scenario documents its camera orientation: ``width`` is
the image's u extent and ``height`` its v extent; with ``readout_axis="rows"`` the rolling shutter
advances down the ``height`` rows. See docs/simulator.md for the table of scenarios.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from occjax.protocol import LineCode, safe_ids
from occjax.sim import trajectory as T
from occjax.sim.emission import EmissionProfile
from occjax.sim.optics import LED, CameraModel, Mirror, mirror_led
from occjax.sim.psf import GlarePSF
from occjax.sim.render import Scene
from occjax.sim.sensor import SensorModel
from occjax.sim.waveform import Constant, random_clock

DEG = np.pi / 180.0


@dataclasses.dataclass(frozen=True)
class LedSpec:
    """kind: "occ" (2FSOOK, needs led_id), "tone" (needs tone_hz) or "illumination".

    normal: emission axis (default down). profile: :class:`EmissionProfile` of the disc (None =
    uniform). rect_m, rect_up: a rectangular panel instead of a disc (a lit window or doorway, a
    wall light; see :class:`occjax.sim.optics.LED`)."""

    kind: str
    position_m: tuple
    led_id: int = -1
    diameter_m: float = 0.17
    tone_hz: float | None = None
    brightness: float = 1.0  # relative to the scenario's led_on_dn
    normal: tuple = (0.0, 0.0, -1.0)
    profile: EmissionProfile | None = None
    rect_m: tuple | None = None
    rect_up: tuple | None = None
    rgb: tuple | None = None  # colour relative to white (colour sensors only)


@dataclasses.dataclass(frozen=True)
class Scenario:
    """Everything random about a recording is drawn by :meth:`scene` and ``trajectory`` from the seed.

    led_on_dn: DN above black of a fully covered pixel on the optical axis, LED on for the whole
    exposure (sets each LED's radiance). ambient_dn: ambient light level in DN per exposure.
    clock_max_offset: LED clock offsets are uniform in +-this (fraction). trajectory:
    ``f(n_frames, fps, rng) -> Trajectory`` (poses at the nominal frame times i / fps).
    motion_during_readout: image each LED at the pose interpolated at its mid-readout time (rolling
    shutter skew between LEDs of a moving camera). frame_jitter_s: Gaussian jitter of frame starts.
    mirrors: specular surfaces (:class:`occjax.sim.optics.Mirror`); each shows a virtual image of
    every modulated (OCC or tone) LED in front of it (scene LEDs of kind "reflection").
    """

    name: str
    description: str
    camera: CameraModel
    sensor: SensorModel
    leds: tuple
    trajectory: Callable
    scheme: str = "2fsook"
    code: LineCode | None = LineCode()
    led_on_dn: float = 200.0
    ambient_dn: float = 8.0
    lambertian_m: float = 1.0
    clock_max_offset: float = 0.01
    imu: T.ImuModel = T.ImuModel()
    default_frames: int = 120
    jpeg_quality: int | None = None
    motion_during_readout: bool = False  # image each LED at the pose of its own readout time
    frame_jitter_s: float = 0.0  # std of the frame start times around i / fps
    mirrors: tuple = ()

    @property
    def radiance_e_per_s(self) -> float:
        return self.led_on_dn / (self.sensor.gain_dn_per_e * self.camera.exposure_s)

    @property
    def ambient_e_per_s(self) -> float:
        return self.ambient_dn / (self.sensor.gain_dn_per_e * self.camera.exposure_s)

    def modulation(self):
        """The scenario's :class:`occjax.modulation.ModulationScheme`: ``code`` itself when it is
        one, else 2FSOOK with the line code ``code`` or tones from the LED specs."""
        from occjax.modulation import ModulationScheme
        from occjax.modulation.fsook import FSOOKScheme
        from occjax.modulation.tone import ToneScheme

        if isinstance(self.code, ModulationScheme):
            return self.code
        if self.scheme == "tone":
            return ToneScheme({s.led_id: s.tone_hz for s in self.leds if s.kind == "tone"})
        if self.code is None:
            raise ValueError(f"scenario {self.name}: OCC LED needs a line code")
        return FSOOKScheme(self.code)

    def scene(self, rng: np.random.Generator) -> Scene:
        """Realise the LEDs: random clock offset and phase per modulated LED, random packet phase."""
        leds = []
        mod = self.modulation()
        rate = mod.symbol_rate_hz or self.camera.fps
        for i, s in enumerate(self.leds):
            if s.kind in ("occ", "tone"):  # modulated: the scheme's waveform for this LED
                wf = mod.waveform(s.led_id, random_clock(rng, self.clock_max_offset, rate), rng)
            elif s.kind == "illumination":
                wf = Constant()
            else:
                raise ValueError(f"scenario {self.name}: unknown LED kind {s.kind!r}")
            leds.append(
                LED(
                    i,
                    s.led_id if s.kind != "illumination" else -1,
                    s.kind,
                    np.asarray(s.position_m, float),
                    s.diameter_m,
                    wf,
                    self.radiance_e_per_s * s.brightness,
                    self.lambertian_m,
                    normal=np.asarray(s.normal, float),
                    profile=s.profile,
                    rect_m=s.rect_m,
                    rect_up=s.rect_up,
                    rgb=s.rgb,
                )
            )
        for mirror in self.mirrors:  # virtual images share their source's waveform (no random draws)
            for src in [led for led in leds if led.kind in ("occ", "tone") and mirror.in_front(led.position_m)]:
                leds.append(mirror_led(src, len(leds), mirror))
        return Scene(leds, self.ambient_e_per_s)


def row_time_for(stripe_px: float, f_hz: float) -> float:
    """Line time giving bands of ``stripe_px`` pixels at ``f_hz`` (eq. 20: w = 1 / (2 f t_r))."""
    return 1.0 / (2.0 * f_hz * stripe_px)


def _paper_camera(**kw) -> CameraModel:
    # Table 3: 600 x 800 px at 20 fps, shutter 1/8000 s. Landscape sensor: 800 wide, 600 rows read
    # out top to bottom (25 ms of the 50 ms frame). t_r = 1/(2 * 4 kHz * 3 px) = 41.67 us.
    base = dict(
        width=800,
        height=600,
        fx=650.0,
        fy=650.0,
        cx=399.5,
        cy=299.5,
        row_time_s=row_time_for(3, 4000.0),
        exposure_s=1 / 8000,
        fps=20.0,
        psf_sigma_px=0.7,
    )
    base.update(kw)
    return CameraModel(**base)


def _occ_ids(n: int, code: LineCode = LineCode()) -> list[int]:
    ids = [i for i in safe_ids(code) if i not in (0, code.n_ids - 1)]
    step = max(1, len(ids) // n)
    return ids[::step][:n]


def _grid_leds(nx, ny, spacing, z, n_occ, code=LineCode(), diameter=0.17):
    """nx x ny ceiling grid centred on (0, 0); ``n_occ`` of them (spread out) are OCC LEDs."""
    xs = (np.arange(nx) - (nx - 1) / 2) * spacing
    ys = (np.arange(ny) - (ny - 1) / 2) * spacing
    pts = [(float(x), float(y), float(z)) for y in ys for x in xs]
    occ_slots = np.linspace(0, len(pts) - 1, n_occ).round().astype(int) if n_occ else []
    ids = iter(_occ_ids(n_occ, code))
    out = []
    for k, p in enumerate(pts):
        if k in set(occ_slots):
            out.append(LedSpec("occ", p, next(ids), diameter))
        else:
            out.append(LedSpec("illumination", p, -1, diameter))
    return tuple(out)


CEILING_Z = 3.0
HAND_Z = 1.0
_PAPER_IDS = _occ_ids(4)
_PAPER_LEDS = (
    LedSpec("occ", (-0.5, -0.35, CEILING_Z), _PAPER_IDS[0]),
    LedSpec("occ", (0.5, -0.35, CEILING_Z), _PAPER_IDS[1]),
    LedSpec("occ", (-0.5, 0.35, CEILING_Z), _PAPER_IDS[2]),
    LedSpec("occ", (0.5, 0.35, CEILING_Z), _PAPER_IDS[3]),
    LedSpec("illumination", (0.0, -0.35, CEILING_Z)),
    LedSpec("illumination", (0.0, 0.35, CEILING_Z)),
)


def paper_table3() -> Scenario:
    return Scenario(
        "paper-table3",
        "Le & Jang Table 3: 800x600 (600 rows), 20 fps, 1/8000 s, 2/4 kHz, 17 cm LEDs 2 m above a hand-held "
        "camera; 4 OCC + 2 illumination LEDs; static camera with hand tremor.",
        _paper_camera(),
        SensorModel(),
        _PAPER_LEDS,
        lambda n, fps, rng: T.static(n, (0.05, -0.03, HAND_Z), 0.0, 0.0, 0.0, tremor_rad=0.3 * DEG, rng=rng),
    )


def paper_grid() -> Scenario:
    s = paper_table3()
    pos = [(x, y, HAND_Z) for y in (-0.3, 0.0, 0.3) for x in (-0.3, 0.0, 0.3)]
    return dataclasses.replace(
        s,
        name="paper-grid",
        description="paper-table3 camera and LEDs; camera visits a 3x3 grid (0.3 m pitch), 24 frames each.",
        trajectory=lambda n, fps, rng: T.grid(n, pos, hold=24, tremor_rad=0.3 * DEG, rng=rng),
        default_frames=216,
    )


def paper_walk() -> Scenario:
    s = paper_table3()
    return dataclasses.replace(
        s,
        name="paper-walk",
        description="paper camera under a 5x5 ceiling grid (0.6 m pitch, 9 OCC); random walk at 0.3 m/s "
        "rms with 3 deg attitude wobble; each LED imaged at the pose of its own readout time.",
        leds=_grid_leds(5, 5, 0.6, CEILING_Z, 9),
        trajectory=lambda n, fps, rng: T.walk(n, fps, ((-0.8, 0.8), (-0.8, 0.8)), HAND_Z, 0.3, 3 * DEG, rng),
        default_frames=400,
        motion_during_readout=True,
    )


def phone_1080p() -> Scenario:
    # Portrait phone: the 1920x1080 landscape sensor is stored rotated (1080 wide x 1920 tall), so
    # its read-out lines are image columns (readout_axis="cols"): 1080 lines x 20 us = 21.6 ms.
    cam = CameraModel(
        width=1080,
        height=1920,
        fx=1500.0,
        fy=1500.0,
        cx=539.5,
        cy=959.5,
        row_time_s=20e-6,
        exposure_s=1 / 10000,
        fps=30.0,
        k1=-0.03,
        k2=0.01,
        readout_axis="cols",
        psf_sigma_px=1.0,
    )
    code = LineCode(symbol_rate_hz=30.0)
    leds = (
        LedSpec("occ", (-0.4, -0.6, CEILING_Z + 0.5), 3),
        LedSpec("occ", (0.4, -0.6, CEILING_Z + 0.5), 9),
        LedSpec("occ", (0.0, 0.0, CEILING_Z + 0.5), 12),
        LedSpec("occ", (-0.4, 0.6, CEILING_Z + 0.5), 20),
        LedSpec("illumination", (0.4, 0.6, CEILING_Z + 0.5)),
        LedSpec("illumination", (0.4, 0.0, CEILING_Z + 0.5)),
    )
    return Scenario(
        "phone-1080p",
        "Portrait phone 1080x1920 (readout along columns, 20 us/line, stripes 6.25/12.5 px), 30 fps, "
        "1/10000 s, mild barrel distortion, LEDs 2.5 m above, 30 symbols/s, 50 us frame-time jitter.",
        cam,
        SensorModel(read_noise_e=2.5),
        leds,
        lambda n, fps, rng: T.static(n, (0.0, 0.0, HAND_Z), 3 * DEG, -2 * DEG, 0.0, tremor_rad=0.3 * DEG, rng=rng),
        code=code,
        default_frames=90,
        frame_jitter_s=50e-6,
    )


def camera_4000x3000_jpeg() -> Scenario:
    cam = CameraModel(
        width=4000,
        height=3000,
        fx=3000.0,
        fy=3000.0,
        cx=1999.5,
        cy=1499.5,
        row_time_s=8e-6,
        exposure_s=1 / 8000,
        fps=10.0,
        k1=-0.02,
        readout_axis="rows",
        psf_sigma_px=1.2,
    )
    return Scenario(
        "camera-4000x3000-jpeg",
        "12 MP camera 4000x3000, 8 us/row (stripes 15.6/31 px), 10 fps, 1/8000 s, gamma 2.2 + JPEG q=90, paper LEDs "
        "2 m above, 10 symbols/s.",
        cam,
        SensorModel(gain_dn_per_e=0.03, full_well_e=9000.0, black_level_dn=0.5, gamma=2.2),
        _PAPER_LEDS,
        lambda n, fps, rng: T.static(n, (0.0, 0.0, HAND_Z), 0.0, 0.0, 0.2, tremor_rad=0.2 * DEG, rng=rng),
        code=LineCode(symbol_rate_hz=10.0),
        led_on_dn=160.0,
        ambient_dn=0.5,
        default_frames=20,
        jpeg_quality=90,
    )


def tone() -> Scenario:
    tones = (1500.0, 2000.0, 2500.0, 3000.0, 3500.0)
    pos = ((-0.5, -0.35), (0.5, -0.35), (-0.5, 0.35), (0.5, 0.35), (0.0, 0.0))
    leds = tuple(
        LedSpec("tone", (x, y, CEILING_Z), i + 1, tone_hz=f)
        for i, ((x, y), f) in enumerate(zip(pos, tones, strict=True))
    )
    leds += (LedSpec("illumination", (0.0, -0.35, CEILING_Z)), LedSpec("illumination", (0.0, 0.35, CEILING_Z)))
    return Scenario(
        "tone",
        "Luxapose-style beacons: 5 LEDs each a constant square-wave tone 1.5..3.5 kHz (crystal clocks, "
        "+-0.1%), paper camera, camera visits a 3x3 grid.",
        _paper_camera(),
        SensorModel(),
        leds,
        lambda n, fps, rng: T.grid(
            n, [(x, y, HAND_Z) for y in (-0.2, 0.2) for x in (-0.2, 0.0, 0.2)], hold=10, tremor_rad=0.3 * DEG, rng=rng
        ),
        scheme="tone",
        code=None,
        clock_max_offset=0.001,
        default_frames=60,
    )


DISTANCES_M = tuple(float(d) for d in range(1, 9))
SWEEP_CEILING_Z = 8.5


def distance_sweep() -> Scenario:
    leds = (
        # spread so that all are in view at 1 m (<= 350 px from the centre) and separate at 8 m (>= 10 px gaps)
        LedSpec("occ", (-0.45, 0.0, SWEEP_CEILING_Z), _PAPER_IDS[0]),
        LedSpec("occ", (0.45, 0.0, SWEEP_CEILING_Z), _PAPER_IDS[1]),
        LedSpec("occ", (0.0, 0.3, SWEEP_CEILING_Z), _PAPER_IDS[2]),
        LedSpec("illumination", (0.0, -0.3, SWEEP_CEILING_Z)),
    )

    def traj(n, fps, rng):
        pos = [(0.0, 0.0, SWEEP_CEILING_Z - d) for d in DISTANCES_M]
        return T.grid(n, pos, hold=max(1, n // len(pos)), tremor_rad=0.2 * DEG, rng=rng)

    return Scenario(
        "distance-sweep",
        "Paper camera level below 3 OCC + 1 illumination LEDs at distances 1..8 m (n_frames/8 frames each), "
        "for symbol-error-rate vs distance.",
        _paper_camera(),
        SensorModel(),
        leds,
        traj,
        default_frames=8 * 48,
    )


def calibration() -> Scenario:
    return Scenario(
        "calibration",
        "Paper camera under a 5x5 ceiling grid (0.6 m pitch, 9 OCC LEDs), static poses held 30 frames (1.5 s, 2.5 packets) each, "
        "roll/pitch uniform in +-25 deg, yaw random, position within +-0.3 m (x, y), +-0.2 m (z).",
        _paper_camera(),
        SensorModel(),
        _grid_leds(5, 5, 0.6, CEILING_Z, 9),
        lambda n, fps, rng: T.calibration(n, 30, (0.0, 0.0, HAND_Z), (0.3, 0.3, 0.2), 25 * DEG, rng),
        default_frames=600,
    )


def tone_calibration(tilt_deg: float = 25.0, hold: int = 5, n_side: int = 3, spacing: float = 0.5, tones=None):
    """A scene ``occjax calibrate`` can calibrate from the CLI alone: 3 x 3 tone beacons (distinct
    frequencies: every frame decodes every ID) seen from static tilted poses."""
    g = (np.arange(n_side) - (n_side - 1) / 2) * spacing
    xy = [(float(x), float(y)) for y in g for x in g]
    tones = tones or [1000.0 + 250 * i for i in range(len(xy))]
    leds = tuple(LedSpec("tone", (x, y, CEILING_Z), i + 1, tone_hz=tones[i]) for i, (x, y) in enumerate(xy))
    return dataclasses.replace(
        tone(),
        name="tone-calibration",
        description=f"Calibration set for `occjax calibrate`: {n_side}x{n_side} tone beacons 1.0-3.0 kHz ({spacing} m "
        f"pitch) on the paper camera, static poses held {hold} frames, roll/pitch within +-{tilt_deg:g} deg, "
        "position within +-0.2 m.",
        leds=leds,
        trajectory=lambda n, fps, rng: T.calibration(
            n, hold, (0.0, 0.0, HAND_Z), (0.2, 0.2, 0.2), np.radians(tilt_deg), rng
        ),
    )


# -- phone photographs ---------------------------------------------------------------------------
# A 12 MP phone held upright: its 4032 x 3024 landscape sensor is stored in portrait (3024 wide x
# 4032 tall), so the read-out lines are the stored image's columns. Exposure 60 us and the veiling
# glare, dome-shaped LED discs, sRGB tone curve and black clamp were matched to real photographs
# (Nokia Lumia 1020, ../shared/real/luxapose-chandelier0): see docs/simulator.md.
PHONE_F_PX = 2900.0  # 26 mm-equivalent lens on 4032 px
# glare matched on the Lumia photos (f = 5620 px; scripts/sim_vs_real_photo.py): 2.5 % of the
# energy in a tail with r0 = 55 px and power 5; the same angles on this lens: px * 2900 / 5620
PHONE_GLARE = GlarePSF(fraction=0.025, r0_px=28.4, power=5.0, radius_px=130)


def phone_camera(scale: float = 1.0, fps: float = 2.0) -> CameraModel:
    """The 12 MP portrait phone camera, or a reduced copy (``scale`` < 1: all pixel sizes, the focal
    length and the glare shrink by ``scale``, the line time grows by ``1 / scale``, so every LED
    covers the same number of subcarrier periods as at full size)."""
    w, h = int(round(3024 * scale)), int(round(4032 * scale))
    g = PHONE_GLARE
    return CameraModel(
        width=w,
        height=h,
        fx=PHONE_F_PX * scale,
        fy=PHONE_F_PX * scale,
        cx=(w - 1) / 2 + 7.3 * scale,
        cy=(h - 1) / 2 - 5.1 * scale,
        row_time_s=15e-6 / scale,
        exposure_s=60e-6,
        fps=fps,
        k1=0.08,
        k2=-0.2,
        p1=0.0008,
        p2=-0.0005,
        k3=0.1,
        readout_axis="cols",
        psf_sigma_px=max(1.0 * scale, 0.5),
        glare=GlarePSF(g.fraction, g.r0_px * scale, g.power, max(int(round(g.radius_px * scale)), 8)),
    )


# From the real photos: the halo's pixel variance is 0.03-0.05 x its mean (linear DN), i.e. about
# 0.04 DN per electron; their dark parts are 1 DN with 0.07 DN rms after the sRGB curve, which
# needs < 0.5 e- of effective read noise (the processor's denoising) and a black clamp.
PHONE_SENSOR = SensorModel(
    gain_dn_per_e=0.04,
    read_noise_e=0.6,
    full_well_e=6000.0,
    black_level_dn=0.08,  # the 1 DN pedestal after the sRGB curve
    dark_current_e_per_s=5.0,
    tone_curve="srgb",
    black_point_e=0.8,
    cfa="RGGB",
    cfa_white=(0.55, 1.0, 0.7),
)
TUNGSTEN = (1.3, 1.0, 0.55)  # a lit doorway, against the white LEDs
WARM_WHITE = (1.1, 1.0, 0.8)
DAYLIGHT = (0.9, 1.0, 1.2)
HALL_CEILING_Z = 3.2
PHOTO_HAND_Z = 1.3
DOME = EmissionProfile("dome", depth=0.1)
HOTSPOT = EmissionProfile("hotspot", spot_gain=1.5, spot_sigma=0.3)


def phone_photo_tone(scale: float = 1.0) -> Scenario:
    """Photos of a 6-beacon tone rig taken walking away from it (see docs/simulator.md)."""
    tones = (2000.0, 2500.0, 3000.0, 3500.0, 4000.0, 5000.0)
    xy = ((0.0, 0.0), (0.45, 0.3), (-0.4, 0.35), (0.3, -0.45), (-0.45, -0.35), (0.85, -0.05))
    leds = tuple(
        LedSpec("tone", (x, y, HALL_CEILING_Z), i + 1, 0.15, tone_hz=f, profile=HOTSPOT if i == 3 else DOME)
        for i, ((x, y), f) in enumerate(zip(xy, tones, strict=True))
    )
    far_wall = (-1.0, 0.0, 0.0)  # the wall behind the rig at x = 4 m faces the camera
    leds += (
        LedSpec(
            "illumination", (4.0, -1.6, 1.05), normal=far_wall, rect_m=(1.0, 2.1), brightness=0.6, rgb=TUNGSTEN
        ),  # doorway
        LedSpec(
            "illumination", (4.0, -0.4, 1.9), normal=far_wall, rect_m=(0.05, 1.2), brightness=1.2, rgb=WARM_WHITE
        ),  # wall light
        LedSpec("illumination", (4.0, 0.7, 1.9), normal=far_wall, rect_m=(0.05, 1.2), brightness=1.2, rgb=WARM_WHITE),
    )
    glossy_wall = Mirror((0.5, 1.2, 1.6), (0.0, -1.0, 0.0), reflectance=0.04, size_m=(7.0, 3.2))
    stations = [(-d, 0.25 * (-1) ** k, PHOTO_HAND_Z) for k, d in enumerate((1.5, 2.5, 3.5, 5.0, 6.5, 8.0))]
    return Scenario(
        "phone-photo-tone",
        "Phone photos (12 MP portrait colour JPEG q=90, 4:2:0; read-out along columns, 15 us/line, 60 us) of "
        "6 tone beacons 2-5 kHz on a 3.2 m ceiling, taken 1.5-8 m away; veiling glare, dome/hot-spot discs, "
        "a glossy side wall (4 % reflections), a lit doorway and two wall lights, lens distortion.",
        phone_camera(scale),
        PHONE_SENSOR,
        leds,
        lambda n, fps, rng: T.photo_series(n, stations, (0.2, 0.0, HALL_CEILING_Z), 1.5 * DEG, rng),
        scheme="tone",
        code=None,
        led_on_dn=80.0,
        ambient_dn=0.0,
        clock_max_offset=0.001,
        default_frames=len(stations),
        jpeg_quality=90,
        mirrors=(glossy_wall,),
    )


def phone_photo_2fsook(scale: float = 1.0) -> Scenario:
    """A 10 fps burst of 12 MP photos of the paper's 2FSOOK rig (see docs/simulator.md)."""
    leds = tuple(dataclasses.replace(s, profile=DOME) if s.kind == "occ" else s for s in _PAPER_LEDS)
    wall = (-1.0, 0.0, 0.0)  # the wall at x = 1 m faces the rig
    leds += (
        LedSpec(
            "illumination", (1.0, -0.9, 2.6), normal=wall, rect_m=(0.6, 0.6), brightness=0.8, rgb=DAYLIGHT
        ),  # window
    )
    glass = Mirror((1.0, 0.2, 2.6), wall, reflectance=0.04, size_m=(1.6, 0.8))  # a glass partition beside it
    camera_at, aim = (0.0, -0.05, HAND_Z), (0.45, 0.0, CEILING_Z)
    roll, pitch, yaw = T.look_at(camera_at, aim)
    return Scenario(
        "phone-photo-2fsook",
        "10 fps burst of phone photos (12 MP portrait colour JPEG q=90, 4:2:0; read-out along columns, 15 us/line, "
        "60 us) of the paper's rig (4 OCC + 2 illumination LEDs, 2/4 kHz, 10 symbols/s) 2 m above, camera tilted "
        "13 deg towards a window; veiling glare, dome discs, a glass partition (4 % reflections), lens distortion.",
        phone_camera(scale, fps=10.0),
        PHONE_SENSOR,
        leds,
        lambda n, fps, rng: T.static(n, camera_at, roll, pitch, yaw, tremor_rad=0.3 * DEG, rng=rng),
        code=LineCode(symbol_rate_hz=10.0),
        led_on_dn=80.0,
        ambient_dn=0.0,
        default_frames=24,
        jpeg_quality=90,
        mirrors=(glass,),
    )


SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "paper-table3": paper_table3,
    "paper-grid": paper_grid,
    "paper-walk": paper_walk,
    "phone-1080p": phone_1080p,
    "camera-4000x3000-jpeg": camera_4000x3000_jpeg,
    "tone": tone,
    "distance-sweep": distance_sweep,
    "calibration": calibration,
    "tone-calibration": tone_calibration,
    "phone-photo-tone": phone_photo_tone,
    "phone-photo-2fsook": phone_photo_2fsook,
}


SCALABLE = ("phone-photo-tone", "phone-photo-2fsook")  # their factories take ``scale``


def get_scenario(name: str, scale: float | None = None) -> Scenario:
    """The scenario ``name``; ``scale`` (phone-photo scenarios only) makes its reduced copy."""
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    if scale is None:
        return SCENARIOS[name]()
    if name not in SCALABLE:
        raise ValueError(f"scenario {name!r} has no scale; scalable: {', '.join(SCALABLE)}")
    if not 0.05 <= float(scale) <= 1.0:
        raise ValueError(f"scale must be in [0.05, 1], got {scale}")
    return SCENARIOS[name](float(scale))

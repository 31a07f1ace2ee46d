"""The settings of :class:`~aprebot.perception.lidar.tracker.BoxTracker` (config section
``lidar_tracking``; its durations in s become LiDAR frames at ``lidar.rate_hz``)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TrackerParams"]


@dataclass(frozen=True)
class TrackerParams:
    """The ``lidar_tracking`` section (:meth:`from_config`; its meaning and units are in
    ``config/default.yaml``), durations turned into frames (the ``*_frames`` fields,
    ``confirm_hits`` and ``motion_speed_after_hits``), and ``inputs.max_track_speed_m_s``."""

    gate_m: float
    gate_slack_m: float
    gate_speed_m_s: float
    confirm_hits: int
    max_coast_frames: int
    tentative_coast_frames: int
    birth_min_points: int
    confirm_nis: float
    motion_window_frames: int
    motion_min_frames: int
    motion_eps_p_m2: float
    motion_eps_v_m_s: float
    static_release_frames: int
    accel_noise_xy_m_s2: float
    accel_noise_z_m_s2: float
    accel_noise_ballistic_m_s2: float
    accel_noise_grounded_z_m_s2: float
    meas_noise_xy_m: float
    meas_noise_z_m: float
    init_vel_sigma_m_s: float
    maneuver_nis: float
    absorb_dt_s: float
    absorb_gate_m: float
    max_speed_m_s: float
    ballistic_fit_ratio: float
    model_fit_decay: float
    model_fit_nis_cap: float
    shape_gain: float
    motion_points_ratio_min: float
    motion_points_ratio_max: float
    motion_speed_after_hits: int
    relabel_jump_m: float
    relabel_start_speed_m_s: float
    keep_still_radius_m: float
    fast_speed_m_s: float
    fast_min_detections: int
    fast_split_detections: int
    fast_split_min_points: int
    fast_min_span_s: float
    fast_sigma_margin: float
    fast_sigma_margin_alone: float
    fast_max_radius_m: float
    fast_parent_gate_m: float
    fast_parent_min_height_m: float
    fast_away_cos: float
    fast_split_clearance_m: float
    fast_max_chi2: float
    poke_speed_m_s: float
    poke_sigma_margin: float
    poke_min_detections: int
    poke_cos: float
    poke_range_m: float
    bounce_restitution: float
    repeat_cost_m: float
    keep_still_min_travel_m: float
    keep_still_frames: int
    slow_window_s: float
    slow_end_s: float
    slow_min_displacement_m: float
    slow_steady_share: float
    slow_min_height_m: float
    ballistic_window_s: float
    ballistic_burst_gap_s: float
    ballistic_max_detections: int
    ballistic_point_sigma_m: float
    ballistic_centroid_sigma_m: float
    ballistic_min_span_s: float
    ballistic_max_chi2: float
    ballistic_cv_margin: float
    ballistic_max_size_m: float
    bounce_pos_sigma_m: float
    bounce_vel_sigma_m_s: float
    bounce_min_speed_m_s: float
    pole_window_s: float
    pole_tip_sigma_m: float
    pole_sigma_margin: float
    pole_max_turn_deg: float
    pole_max_speed_m_s: float

    @staticmethod
    def from_config(cfg) -> "TrackerParams":
        """From the ``lidar_tracking`` section; its durations (s) become frames at ``lidar.rate_hz``."""
        lt = cfg.lidar_tracking
        rate = cfg.lidar.rate_hz
        frames = {"max_coast_frames": max(0, round(lt.max_coast_s * rate)),
                  "tentative_coast_frames": max(0, round(lt.tentative_coast_s * rate)),
                  # consistent detections over confirm_s: one at its start and one per frame after
                  "confirm_hits": max(2, round(lt.confirm_s * rate) + 1),
                  "motion_window_frames": max(2, round(lt.motion_window_s * rate)),
                  "motion_min_frames": max(2, round(lt.motion_min_s * rate)),
                  "motion_speed_after_hits": max(0, round(lt.motion_speed_after_s * rate)),
                  "static_release_frames": max(1, round(lt.static_release_s * rate)),
                  "keep_still_frames": max(0, round(lt.keep_still_max_s * rate))}
        names = [f for f in TrackerParams.__dataclass_fields__ if f != "max_speed_m_s" and f not in frames]
        return TrackerParams(**{f: getattr(lt, f) for f in names}, **frames,
                             max_speed_m_s=cfg.inputs.max_track_speed_m_s)

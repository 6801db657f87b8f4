"""The endoscope: what it sees over seeded resets, and the paper's 64 x 64 grey frame."""
import pytest
import torch

from rlman_ms import geometry as geo
from rlman_ms.wrappers import EndoscopeGreyWrapper
from conftest import make


def project(points, param):
    """World points (N, 3) -> pixel (u, v) and depth with the camera's OpenCV parameters."""
    ext = param["extrinsic_cv"][0].double()
    K = param["intrinsic_cv"][0].double()
    cam = points.double() @ ext[:3, :3].T + ext[:3, 3]
    uv = cam @ K.T
    return uv[:, :2] / uv[:, 2:], cam[:, 2]


def in_image(uv, depth, margin=2):
    return bool(torch.all((uv[:, 0] >= margin) & (uv[:, 0] < geo.ENDOSCOPE_WIDTH - margin)
                          & (uv[:, 1] >= margin) & (uv[:, 1] < geo.ENDOSCOPE_HEIGHT - margin)
                          & (depth > geo.ENDOSCOPE_NEAR) & (depth < geo.ENDOSCOPE_FAR)))


@pytest.mark.parametrize("env_id,randomization", [("RlmanReachTarget-v1", ["tool_pos", "target"]), ("RlmanReachRail-v1", "E5")])
def test_endoscope_sees_tool_rail_and_target_over_100_resets(env_id, randomization):
    env = make(env_id, obs_mode="segmentation", randomization=randomization)
    u = env.unwrapped
    ids = {obj.name: i for i, obj in u.segmentation_id_map.items()}
    goal_name = "target" if "Target" in env_id else "rail"
    seen = {"jaw_left_link": 0, "jaw_right_link": 0, goal_name: 0}
    for seed in range(100):
        obs, _ = env.reset(seed=seed)
        seg = obs["sensor_data"]["endoscope"]["segmentation"][0, ..., 0]
        for name in seen:
            seen[name] += int((seg == ids[name]).any().item())
        param = obs["sensor_param"]["endoscope"]
        points = [u.agent.tcp_pos, u.goal_pos]
        if goal_name == "rail":
            pose = u.rail.pose
            from rlman_ms.utils.quat import quat_rotate

            points.append(pose.p + quat_rotate(pose.q, u.rail.bbox_corners[None]).reshape(-1, 3))
            # the whole rail stays in frame
            mask = seg == ids["rail"]
            assert not (mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any()), seed
        uv, depth = project(torch.cat(points), param)
        assert in_image(uv, depth), (seed, uv)
    env.close()
    print(env_id, "resets in which each is visible in the segmentation:", seen)
    assert seen["jaw_left_link"] == 100 and seen["jaw_right_link"] == 100
    # Everything is in the frustum every time; the 5 mm target can hide behind the 8.4 mm shaft
    # (the instrument comes from above, between camera and target) in about 2 % of resets.
    assert seen[goal_name] >= (98 if goal_name == "target" else 100)


def test_grey_wrapper_gives_the_papers_64x64_frame():
    env = EndoscopeGreyWrapper(make("RlmanReachTarget-v1", obs_mode="rgb"))
    obs, _ = env.reset(seed=0)
    assert obs.shape == (1, 64, 64, 1) and obs.dtype == torch.uint8
    assert env.observation_space.contains(obs.numpy())
    obs2, *_ = env.step(torch.tensor([[1.0, 1.0, 0.0, 1.0]]))
    assert obs2.float().std() > 1.0 and not torch.equal(obs, obs2)  # the tool moved in the image
    both = EndoscopeGreyWrapper(make("RlmanReachTarget-v1", obs_mode="rgb"), include_state=True)
    o, _ = both.reset(seed=0)
    assert o["image"].shape == (1, 64, 64, 1) and o["state"].ndim == 2
    with pytest.raises(ValueError, match="rgb"):
        EndoscopeGreyWrapper(make("RlmanReachTarget-v1", obs_mode="state"))


def test_reach_target_two_views_see_tool_and_target_and_show_depth():
    """views="two_views": the closer endoscope and the side camera both keep the tool tip and the
    target in frame over random starts and targets, the image kind stacks them as two channels,
    and a 3 mm move of the target along the endoscope's view ray, which the paper's frame can
    miss (results/image_observability.csv), changes the two-channel frame."""
    from mani_skill.utils.structs.pose import Pose

    from rlman_ms.learning import make_env

    env = make("RlmanReachTarget-v1", obs_mode="rgb", views="two_views", randomization=["tool_pos", "target"])
    u = env.unwrapped
    for seed in range(20):
        obs, _ = env.reset(seed=seed)
        for cam, (width, height) in (("endoscope", (geo.ENDOSCOPE_WIDTH, geo.ENDOSCOPE_HEIGHT)),
                                     ("side", (geo.SIDE_CAMERA_SIZE, geo.SIDE_CAMERA_SIZE))):
            assert obs["sensor_data"][cam]["rgb"].shape == (1, height, width, 3)
            uv, depth = project(torch.cat([u.agent.tcp_pos, u.goal_pos]), obs["sensor_param"][cam])
            assert bool(torch.all((uv[:, 0] >= 2) & (uv[:, 0] < width - 2) & (uv[:, 1] >= 2) & (uv[:, 1] < height - 2)
                                  & (depth > geo.ENDOSCOPE_NEAR))), (seed, cam, uv)
    env.close()
    with pytest.raises(ValueError, match="views"):
        make("RlmanReachTarget-v1", views="stereo")

    image = make_env("RlmanReachTarget-v1", "image", views="two_views", control_mode="pd_ee_delta_pos")
    assert image.observation_space.shape == (64, 64, 2)
    u = image.unwrapped
    ray = torch.as_tensor(geo.CLOSE_ENDOSCOPE_TARGET - geo.CLOSE_ENDOSCOPE_EYE, dtype=torch.float32)
    ray = ray / torch.linalg.norm(ray)

    def frame(pos):
        u.target.set_pose(Pose.create_from_pq(pos))
        return image.env.observation(u.get_obs(u.get_info()))[0].to(torch.int32)

    changed = 0
    for seed in range(10):
        image.reset(seed=seed)
        target = u.target.pose.p.clone()
        base = frame(target)
        changed += int((frame(target + 0.003 * ray) - base)[..., 1].abs().max() > 0)  # the side channel
    image.close()
    assert changed == 10


def test_frame_coords_put_the_target_where_the_frames_show_it():
    """EndoscopeGreyWrapper.frame_coords: the target's projected centre, in each two_views
    camera's [-1, 1] frame coordinates, lies within a pixel of the centroid of the target's
    segmented pixels over random targets where the tool does not hide part of it, for a batch of
    points at once (target and tool tip)."""
    base = make("RlmanReachTarget-v1", obs_mode="rgb+segmentation", views="two_views", randomization=["tool_pos", "target"])
    env = EndoscopeGreyWrapper(base, camera=None)
    u = base.unwrapped
    target_id = next(i for i, obj in u.segmentation_id_map.items() if obj.name == "target")
    scenery = torch.tensor([0, target_id] + [i for i, obj in u.segmentation_id_map.items() if obj.name == "table"])
    checked = 0
    for seed in range(10):
        env.reset(seed=seed)
        raw = u.get_obs(u.get_info())
        coords = env.frame_coords(torch.stack([u.goal_pos, u.agent.tcp_pos], dim=1))
        assert coords.shape == (1, 2, 2, 2)
        for view, camera in enumerate(env.cameras):
            seg = raw["sensor_data"][camera]["segmentation"][0, ..., 0]
            rows, cols = torch.nonzero(seg == target_id, as_tuple=True)
            height, width = seg.shape
            near = seg[max(int(rows.min()) - 3, 0):int(rows.max()) + 4, max(int(cols.min()) - 3, 0):int(cols.max()) + 4] \
                if len(rows) else seg
            if not torch.isin(near, scenery).all():
                continue  # the tool is in front of the target or next to it: the centroid would be off
            checked += 1
            centroid = torch.stack([(cols.double().mean() + 0.5) / width, (rows.double().mean() + 0.5) / height]) * 2 - 1
            pixel = 2.0 / torch.tensor([width, height], dtype=torch.double)
            assert torch.all((coords[0, view, 0].double() - centroid).abs() < pixel), (seed, camera, coords, centroid)
            assert bool(torch.all(coords[0, view, 1].abs() < 1.0)), (seed, camera)  # the tool tip is in frame
    env.close()
    assert checked >= 10  # of the 20 views

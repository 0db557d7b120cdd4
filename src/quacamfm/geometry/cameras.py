"""A typed batch of pinhole cameras and exact conversions between conventions.

Internal convention (the only one used inside the package):

* ``R_cam_from_world`` ``(..., 3, 3)`` and ``t_cam_from_world`` ``(..., 3)`` in **OpenCV**
  axes (+X right, +Y down, +Z forward), column vectors:
  ``x_cam = R_cam_from_world @ x_world + t_cam_from_world``. COLMAP uses the same.
* ``focal_px`` ``(..., 2)`` = (fx, fy) and ``principal_px`` ``(..., 2)`` = (cx, cy) in pixels,
  pixel centres at integer + 0.5 is *not* assumed: ``u = fx X/Z + cx``.
* ``image_hw`` ``(..., 2)`` = (H, W) in pixels.

Border conventions (see PROTOCOL.md):

* PyTorch3D / CO3D: row vectors ``X_cam = X_world R + T``, axes +X left, +Y up, +Z forward,
  intrinsics in isotropic NDC: with ``s = min(H, W) / 2``, ``f_px = f_ndc s`` and
  ``p_px = (W/2, H/2) - p_ndc s``. ``R_cv = F R^T``, ``t_cv = F T`` with ``F = diag(-1,-1,1)``.
* OpenGL / NeRF / nerfstudio: ``camera_to_world`` 4x4 with +Y up and the camera looking down
  -Z: ``c2w_gl = c2w_cv @ diag(1, -1, -1, 1)``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

from .quaternion import check_rotmat

__all__ = [
    "Cameras",
    "FLIP_P3D",
    "camera_centres",
    "focal_px_to_ndc",
    "mirror_x",
    "mirror_poses_x",
    "mirror_principal_x",
    "pytorch3d_to_opencv",
    "opencv_to_pytorch3d",
]

#: ``diag(-1, -1, 1)``: maps PyTorch3D camera axes to OpenCV camera axes (and back).
FLIP_P3D = (-1.0, -1.0, 1.0)


def _flip(like: torch.Tensor) -> torch.Tensor:
    return torch.tensor(FLIP_P3D, dtype=like.dtype, device=like.device)


def focal_px_to_ndc(focal_px: torch.Tensor, image_hw: torch.Tensor) -> torch.Tensor:
    """``focal_px (..., 2)`` (fx, fy) of images ``image_hw (..., 2)`` (H, W) -> the isotropic NDC
    focal lengths ``f_px / s`` with ``s = min(H, W) / 2`` (PyTorch3D / CO3D, module docstring):
    1.0 is a 90-degree field of view across the shorter side."""
    focal_px = torch.as_tensor(focal_px)
    image_hw = torch.as_tensor(image_hw, dtype=focal_px.dtype, device=focal_px.device)
    if focal_px.shape[-1:] != (2,) or image_hw.shape[-1:] != (2,):
        raise ValueError(f"focal_px and image_hw must end in 2, got {tuple(focal_px.shape)} and "
                         f"{tuple(image_hw.shape)}")
    return focal_px / (image_hw.min(dim=-1).values[..., None] / 2.0)


def mirror_x(
    R_cam_from_world: torch.Tensor,
    t_cam_from_world: torch.Tensor,
    principal_px: torch.Tensor,
    image_width: float | torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The cameras that see the left-right mirror images of what these cameras see.

    Mirroring the world in its x axis (``x -> S x``, ``S = diag(-1, 1, 1)``) and every image
    left-right (``u -> W - u`` in the continuous pixel coordinates of the module docstring) is
    an exact symmetry of the OpenCV pinhole projection: ``R' = S R S`` (still a rotation),
    ``t' = S t``, ``cx' = W - cx``; focal lengths and ``cy`` are unchanged.

    Args:
        R_cam_from_world: ``(..., 3, 3)``; t_cam_from_world: ``(..., 3)`` (OpenCV).
        principal_px: ``(..., 2)`` (cx, cy) in pixels.
        image_width: ``W`` in pixels (a number or broadcastable to ``(...)``).

    Returns:
        ``(R', t', principal')``; applying it twice gives back the input.
    """
    R = torch.as_tensor(R_cam_from_world)
    t = torch.as_tensor(t_cam_from_world)
    p = torch.as_tensor(principal_px)
    if R.shape[-2:] != (3, 3) or t.shape[-1:] != (3,) or p.shape[-1:] != (2,) or not (
            R.shape[:-2] == t.shape[:-1] == p.shape[:-1]):
        raise ValueError(f"mirror_x needs R (..., 3, 3), t (..., 3) and principal_px (..., 2) "
                         f"with one batch shape, got {tuple(R.shape)}, {tuple(t.shape)} and "
                         f"{tuple(p.shape)}")
    return (*mirror_poses_x(R, t), mirror_principal_x(p, image_width))


def mirror_poses_x(R_cam_from_world: torch.Tensor,
                   t_cam_from_world: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The poses of :func:`mirror_x`: ``(S R S, S t)``, ``S = diag(-1, 1, 1)`` (an involution,
    so it also mirrors mirrored poses back). ``R (..., 3, 3)``, ``t (..., 3)`` (OpenCV)."""
    R = torch.as_tensor(R_cam_from_world)
    t = torch.as_tensor(t_cam_from_world)
    if R.shape[-2:] != (3, 3) or t.shape[-1:] != (3,) or R.shape[:-2] != t.shape[:-1]:
        raise ValueError(f"mirror_poses_x needs R (..., 3, 3) and t (..., 3) with one batch "
                         f"shape, got {tuple(R.shape)} and {tuple(t.shape)}")
    s = torch.tensor((-1.0, 1.0, 1.0), dtype=R.dtype, device=R.device)
    return s[:, None] * R * s, t * s.to(t.dtype)  # S R S: row i, column j scaled by s_i s_j


def mirror_principal_x(principal_px: torch.Tensor,
                       image_width: float | torch.Tensor) -> torch.Tensor:
    """The principal points of :func:`mirror_x`: ``cx' = W - cx``, ``cy`` unchanged.
    ``principal_px (..., 2)`` in pixels, ``image_width`` a number or broadcastable to
    ``(...)``."""
    p = torch.as_tensor(principal_px)
    if p.shape[-1:] != (2,):
        raise ValueError(f"mirror_principal_x needs principal_px (..., 2), got {tuple(p.shape)}")
    out = p.clone()
    out[..., 0] = torch.as_tensor(image_width, dtype=p.dtype, device=p.device) - p[..., 0]
    return out


def camera_centres(R_cam_from_world: torch.Tensor, t_cam_from_world: torch.Tensor) -> torch.Tensor:
    """Camera centres in world coordinates, ``C = -R^T t``: ``(..., 3, 3)``, ``(..., 3)`` ->
    ``(..., 3)``."""
    return -(R_cam_from_world.transpose(-1, -2) @ t_cam_from_world[..., None])[..., 0]


def pytorch3d_to_opencv(R: torch.Tensor, T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """PyTorch3D/CO3D row-vector ``R (..., 3, 3)``, ``T (..., 3)`` (``X_cam = X_world R + T``,
    +X left, +Y up) -> OpenCV ``(R_cam_from_world, t_cam_from_world)``: ``F R^T``, ``F T``."""
    R, T = torch.as_tensor(R), torch.as_tensor(T)
    F = _flip(R)
    return F[:, None] * R.transpose(-1, -2), F * T


def opencv_to_pytorch3d(
    R_cam_from_world: torch.Tensor, t_cam_from_world: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Inverse of :func:`pytorch3d_to_opencv`: OpenCV ``cam_from_world`` ``(..., 3, 3)``,
    ``(..., 3)`` -> PyTorch3D row-vector ``(R, T)``."""
    F = _flip(R_cam_from_world)
    return (F[:, None] * R_cam_from_world).transpose(-1, -2), F * t_cam_from_world


@dataclass
class Cameras:
    """Batch of pinhole cameras, ``cam_from_world`` in OpenCV axes (see module docstring).

    Attributes:
        R_cam_from_world: ``(..., 3, 3)`` rotation.
        t_cam_from_world: ``(..., 3)`` translation.
        focal_px: ``(..., 2)`` (fx, fy) in pixels.
        principal_px: ``(..., 2)`` (cx, cy) in pixels.
        image_hw: ``(..., 2)`` (H, W) in pixels.
    """

    R_cam_from_world: torch.Tensor
    t_cam_from_world: torch.Tensor
    focal_px: torch.Tensor
    principal_px: torch.Tensor
    image_hw: torch.Tensor

    def __post_init__(self) -> None:
        batch = self.R_cam_from_world.shape[:-2]
        expect = {
            "R_cam_from_world": (*batch, 3, 3),
            "t_cam_from_world": (*batch, 3),
            "focal_px": (*batch, 2),
            "principal_px": (*batch, 2),
            "image_hw": (*batch, 2),
        }
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, torch.Tensor):
                v = torch.as_tensor(v, dtype=self.R_cam_from_world.dtype)
                setattr(self, f.name, v)
            if tuple(v.shape) != expect[f.name]:
                raise ValueError(
                    f"Cameras.{f.name} has shape {tuple(v.shape)}, expected {expect[f.name]}"
                )

    # ------------------------------------------------------------------ basics
    @property
    def batch_shape(self) -> torch.Size:
        return self.R_cam_from_world.shape[:-2]

    def __len__(self) -> int:
        return self.batch_shape[0] if self.batch_shape else 1

    def __getitem__(self, idx) -> Cameras:
        return Cameras(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    def to(self, *args, **kwargs) -> Cameras:
        return Cameras(**{f.name: getattr(self, f.name).to(*args, **kwargs) for f in fields(self)})

    def validate(self, name: str = "cameras") -> None:
        """Raise ``ValueError`` if any rotation is not a rotation or any value is not finite."""
        check_rotmat(self.R_cam_from_world, f"{name}.R_cam_from_world")
        for f in fields(self):
            if not torch.isfinite(getattr(self, f.name)).all():
                raise ValueError(f"{name}.{f.name} contains NaN or infinite values")

    @staticmethod
    def cat(cams: list[Cameras], dim: int = 0) -> Cameras:
        return Cameras(
            **{
                f.name: torch.cat([getattr(c, f.name) for c in cams], dim=dim)
                for f in fields(Cameras)
            }
        )

    @staticmethod
    def stack(cams: list[Cameras], dim: int = 0) -> Cameras:
        return Cameras(
            **{
                f.name: torch.stack([getattr(c, f.name) for c in cams], dim=dim)
                for f in fields(Cameras)
            }
        )

    @property
    def centers_world(self) -> torch.Tensor:
        """Camera centres in world coordinates, ``(..., 3)``: ``C = -R^T t``."""
        return camera_centres(self.R_cam_from_world, self.t_cam_from_world)

    @property
    def world_from_cam(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(R_world_from_cam, t_world_from_cam)`` in OpenCV axes."""
        Rt = self.R_cam_from_world.transpose(-1, -2)
        return Rt, self.centers_world

    @property
    def K(self) -> torch.Tensor:
        """Intrinsic matrices ``(..., 3, 3)`` in pixels."""
        K = torch.zeros(
            (*self.batch_shape, 3, 3), dtype=self.focal_px.dtype, device=self.focal_px.device
        )
        K[..., 0, 0] = self.focal_px[..., 0]
        K[..., 1, 1] = self.focal_px[..., 1]
        K[..., 0, 2] = self.principal_px[..., 0]
        K[..., 1, 2] = self.principal_px[..., 1]
        K[..., 2, 2] = 1.0
        return K

    def project(self, points_world: torch.Tensor) -> torch.Tensor:
        """Project world points ``(..., P, 3)`` to pixels ``(..., P, 2)`` (OpenCV model)."""
        x = (
            points_world @ self.R_cam_from_world.transpose(-1, -2)
            + self.t_cam_from_world[..., None, :]
        )
        uv = x[..., :2] / x[..., 2:3]
        return uv * self.focal_px[..., None, :] + self.principal_px[..., None, :]

    # -------------------------------------------------------- PyTorch3D / CO3D
    @classmethod
    def from_pytorch3d(
        cls,
        R: torch.Tensor,
        T: torch.Tensor,
        focal_ndc: torch.Tensor,
        principal_ndc: torch.Tensor,
        image_hw: torch.Tensor,
    ) -> Cameras:
        """From PyTorch3D/CO3D row-vector ``R (...,3,3)``, ``T (...,3)`` and isotropic NDC
        intrinsics (``focal_ndc``, ``principal_ndc`` ``(..., 2)``) for images ``image_hw`` (H, W).
        """
        R = torch.as_tensor(R)
        R_cv, t_cv = pytorch3d_to_opencv(R, T)
        image_hw = torch.as_tensor(image_hw, dtype=R.dtype)
        s = image_hw.min(dim=-1).values[..., None] / 2.0
        wh = image_hw.flip(-1)
        focal_px = torch.as_tensor(focal_ndc, dtype=R.dtype) * s
        principal_px = wh / 2.0 - torch.as_tensor(principal_ndc, dtype=R.dtype) * s
        return cls(R_cv, t_cv, focal_px, principal_px, image_hw)

    def to_pytorch3d(self) -> dict[str, torch.Tensor]:
        """Return ``{"R", "T", "focal_ndc", "principal_ndc", "image_hw"}`` (PyTorch3D/CO3D)."""
        R, T = opencv_to_pytorch3d(self.R_cam_from_world, self.t_cam_from_world)
        s = self.image_hw.min(dim=-1).values[..., None] / 2.0
        wh = self.image_hw.flip(-1)
        return {
            "R": R,
            "T": T,
            "focal_ndc": focal_px_to_ndc(self.focal_px, self.image_hw),
            "principal_ndc": (wh / 2.0 - self.principal_px) / s,
            "image_hw": self.image_hw,
        }

    # ------------------------------------------------------ OpenGL / nerfstudio
    @classmethod
    def from_opengl_c2w(
        cls,
        c2w: torch.Tensor,
        focal_px: torch.Tensor,
        principal_px: torch.Tensor,
        image_hw: torch.Tensor,
    ) -> Cameras:
        """From OpenGL ``camera_to_world`` ``(..., 3 or 4, 4)`` (+Y up, looking down -Z)."""
        c2w = torch.as_tensor(c2w)
        R_w_gl = c2w[..., :3, :3]
        C = c2w[..., :3, 3]
        flip = torch.tensor([1.0, -1.0, -1.0], dtype=c2w.dtype, device=c2w.device)
        R_w_cv = R_w_gl * flip  # scale columns
        R_cv = R_w_cv.transpose(-1, -2)
        t_cv = -(R_cv @ C[..., None])[..., 0]
        return cls(
            R_cv,
            t_cv,
            torch.as_tensor(focal_px, dtype=c2w.dtype),
            torch.as_tensor(principal_px, dtype=c2w.dtype),
            torch.as_tensor(image_hw, dtype=c2w.dtype),
        )

    def to_opengl_c2w(self) -> torch.Tensor:
        """OpenGL ``camera_to_world`` ``(..., 4, 4)`` (+Y up, looking down -Z)."""
        R_w_cv, C = self.world_from_cam
        flip = torch.tensor([1.0, -1.0, -1.0], dtype=C.dtype, device=C.device)
        out = torch.zeros((*self.batch_shape, 4, 4), dtype=C.dtype, device=C.device)
        out[..., :3, :3] = R_w_cv * flip
        out[..., :3, 3] = C
        out[..., 3, 3] = 1.0
        return out

    # ---------------------------------------------------- OpenCV 4x4 matrices
    def to_cam_from_world_4x4(self) -> torch.Tensor:
        """OpenCV/COLMAP world-to-camera ``(..., 4, 4)``."""
        out = torch.zeros(
            (*self.batch_shape, 4, 4),
            dtype=self.t_cam_from_world.dtype,
            device=self.t_cam_from_world.device,
        )
        out[..., :3, :3] = self.R_cam_from_world
        out[..., :3, 3] = self.t_cam_from_world
        out[..., 3, 3] = 1.0
        return out


def crop_to_original_intrinsics(
    focal_crop: torch.Tensor, principal_crop: torch.Tensor, crop_size: int,
    original_hw: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Map intrinsics of the centred square crop (side ``crop_size`` px) back to the original
    photo ``(H, W)``: with ``m = min(H, W)``, ``f = f_crop m / S`` and
    ``p = p_crop m / S + ((W - m) / 2, (H - m) / 2)``. Shapes ``(N, 2)``, float64."""
    hw = torch.as_tensor(original_hw, dtype=torch.float64)
    m = hw.min(dim=-1).values[:, None]
    s = m / float(crop_size)
    offset = torch.stack([(hw[:, 1] - m[:, 0]) / 2, (hw[:, 0] - m[:, 0]) / 2], -1)
    f = torch.as_tensor(focal_crop, dtype=torch.float64) * s
    p = torch.as_tensor(principal_crop, dtype=torch.float64) * s + offset
    return f, p

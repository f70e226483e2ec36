"""Roll out scripted experts and write LeRobotDataset v3 files with LeRobot's own writer."""


def record_dataset(*args, **kwargs):
    """See :func:`lerobot_ddpm_head.recording.recorder.record_dataset` (imported lazily: it pulls in mujoco)."""
    from lerobot_ddpm_head.recording.recorder import record_dataset as _record

    return _record(*args, **kwargs)


__all__ = ["record_dataset"]

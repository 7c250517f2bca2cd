"""Keys renamed to one word per idea (docs/glossary.md) still work, with a deprecation
message naming the new key; a checkpoint's config of the old names resumes."""

import pytest

from bilevel_torchrl.config import RENAMED_UPPER, check_resume, compose, load_config


def test_old_upper_keys_on_the_command_line_set_the_new_fields_with_a_warning():
    raw = compose("smoke", ["upper.start_target=[0.1,-0.1]", "upper.inner_frames=7",
                            "upper.features=[time,inner_frames]"])
    with pytest.warns(FutureWarning) as seen:
        cfg = load_config(raw)
    assert cfg.upper.start_config == (0.1, -0.1)
    assert cfg.upper.phase_frames == 7
    assert cfg.upper.features == ("time", "frames_trained")
    said = " ".join(str(w.message) for w in seen)
    for old, new in RENAMED_UPPER.items():
        assert f"upper.{old} is now upper.{new}" in said
    assert "'inner_frames' is now 'frames_trained'" in said


def test_the_new_keys_give_no_warning(recwarn):
    cfg = load_config(compose("smoke", ["upper.start_config=[0.1,-0.1]", "upper.phase_frames=7"]))
    assert cfg.upper.start_config == (0.1, -0.1) and cfg.upper.phase_frames == 7
    assert not [w for w in recwarn if issubclass(w.category, FutureWarning)]


def test_a_checkpoint_config_with_the_old_names_is_the_same_experiment():
    cfg = load_config(compose("smoke"))
    saved = cfg.to_dict()
    up = dict(saved["upper"])
    up["start_target"] = up.pop("start_config")
    up["inner_frames"] = up.pop("phase_frames")
    saved["upper"] = up
    assert check_resume(saved, cfg) == []
    up["inner_frames"] = up["inner_frames"] + 1  # a real change is still refused
    with pytest.raises(ValueError, match="upper.phase_frames"):
        check_resume(saved, cfg)

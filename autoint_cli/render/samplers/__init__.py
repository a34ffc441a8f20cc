"""Samplers: where along each ray a model evaluates its networks (`base` has the protocol)."""

from .base import Probe, RaySamples, Sampler, SamplerConfig, SamplerSpec, uniform_samples
from .registry import (
    build_sampler,
    default_settings,
    register,
    registered,
    sampler_names,
    sampler_spec,
    sampler_specs,
    untrained_kinds,
    untrained_sampler,
)

__all__ = ["Probe", "RaySamples", "Sampler", "SamplerConfig", "SamplerSpec", "build_sampler"]
__all__ += ["default_settings", "register", "registered", "sampler_names", "sampler_spec"]
__all__ += ["sampler_specs", "uniform_samples", "untrained_kinds", "untrained_sampler"]

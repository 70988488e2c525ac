"""INFORM jobs for the DX200: typed structure, parser, validator and the layer-job writer.

- :mod:`.job`: :class:`Job`, :class:`Position`, :class:`Instruction`, :class:`Motion`, :func:`format_job`
- :mod:`.parser`: :func:`parse_job` (``.JBI`` text -> Job), :class:`InformSyntaxError`
- :mod:`.validate`: :func:`validate`, :func:`check_text`, :func:`check_file` (issues with file lines)
- :mod:`.writer`: :class:`LayerJob`, :class:`WriterConfig`, :func:`write_layer_job`, :func:`write_camera_job`,
  :func:`layer_job_lines` (the lines a layer's job needs)
- :mod:`.from_plan`: :func:`layer_job_from_plan` (a layer of ``arcloop.plan.plan.Plan`` in driving order),
  :func:`camera_job_from_plan`
- :mod:`.names`: :func:`layer_job_name` (``<PREFIX>_L<nnn>`` / ``<PREFIX>_C<nnn>``, the prefix shortened)

Controller constants (pulses per degree, name and line limits) are in :mod:`arcloop.dx200.constants`.
"""
from arcloop.inform.job import Instruction, Job, Motion, Position, format_job, split_position_name
from arcloop.inform.parser import InformSyntaxError, parse_instruction, parse_job
from arcloop.inform.validate import CheckResult, Issue, ValidationConfig, check_file, check_text, job_name_problem, validate
from arcloop.inform.from_plan import camera_job_from_plan, layer_job_from_plan
from arcloop.inform.names import layer_job_name, layer_job_names
from arcloop.inform.writer import (DRY_RUN_COMMENT, JobWriteError, LayerJob, WriterConfig, WrittenJobs, format_speed,
                                   format_timer, layer_job_lines, sanitize_job_name, write_camera_job, write_layer_job)

__all__ = ["Instruction", "Job", "Motion", "Position", "format_job", "split_position_name", "InformSyntaxError",
           "parse_instruction", "parse_job", "CheckResult", "Issue", "ValidationConfig", "check_file", "check_text",
           "job_name_problem", "validate", "JobWriteError", "LayerJob", "WriterConfig", "WrittenJobs", "format_speed",
           "sanitize_job_name", "write_layer_job", "layer_job_from_plan", "camera_job_from_plan", "layer_job_name",
           "layer_job_names", "DRY_RUN_COMMENT", "format_timer", "layer_job_lines", "write_camera_job"]

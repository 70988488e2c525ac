"""INFORM jobs for the DX200: typed structure, parser, validator and the layer-job writer.

- :mod:`.job`: :class:`Job`, :class:`Position`, :class:`Instruction`, :class:`Motion`, :func:`format_job`
- :mod:`.parser`: :func:`parse_job` (``.JBI`` text -> Job), :class:`InformSyntaxError`
- :mod:`.validate`: :func:`validate`, :func:`check_text`, :func:`check_file` (issues with file lines)
- :mod:`.writer`: :class:`LayerJob`, :class:`WriterConfig`, :func:`write_layer_job`
- :mod:`.from_plan`: :func:`layer_job_from_plan` (a layer of ``arcloop.plan.plan.Plan`` in driving order)

Controller constants (pulses per degree, name and line limits) are in :mod:`arcloop.dx200.constants`.
"""
from arcloop.inform.job import Instruction, Job, Motion, Position, format_job, split_position_name
from arcloop.inform.parser import InformSyntaxError, parse_instruction, parse_job
from arcloop.inform.validate import CheckResult, Issue, ValidationConfig, check_file, check_text, job_name_problem, validate
from arcloop.inform.from_plan import layer_job_from_plan
from arcloop.inform.writer import JobWriteError, LayerJob, WriterConfig, WrittenJobs, format_speed, sanitize_job_name, write_layer_job

__all__ = ["Instruction", "Job", "Motion", "Position", "format_job", "split_position_name", "InformSyntaxError",
           "parse_instruction", "parse_job", "CheckResult", "Issue", "ValidationConfig", "check_file", "check_text",
           "job_name_problem", "validate", "JobWriteError", "LayerJob", "WriterConfig", "WrittenJobs", "format_speed",
           "sanitize_job_name", "write_layer_job", "layer_job_from_plan"]

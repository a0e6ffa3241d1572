"""Frozen configs of the sweep command: where trials run (Ray) and how the report aggregates seeds."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SweepConfig:
    """Where the trials of a sweep go and how Ray schedules them."""

    root: str = "runs"
    """Parent of the sweep's folder: trials go to ROOT/NAME/<trial>/ (on a cluster: a path that every node mounts)."""
    address: str = ""
    """Ray cluster to join: auto, HOST:PORT or ray://HOST:PORT; empty: $RAY_ADDRESS if set, else a local Ray that the command starts and stops."""
    num_cpus: int = 0
    """CPUs of the local Ray, CPUs (0: all of this machine's); not used on a cluster."""
    cpus_per_trial: float = 1.0
    """CPUs Ray reserves for each trial, CPUs."""
    max_retries: int = 3
    """Times a trial whose worker died is started again (from its own resume.pt), retries."""
    stop_timeout_s: float = 60.0
    """After Ctrl-C, how long a trial may take to write its resume checkpoint before it is killed, s."""

    def __post_init__(self) -> None:
        if not self.root:
            raise ValueError(f"root must be a directory, got {self.root!r}")
        if not isinstance(self.num_cpus, int) or self.num_cpus < 0:
            raise ValueError(f"num_cpus must be an integer >= 0, got {self.num_cpus!r}")
        if not self.cpus_per_trial > 0:
            raise ValueError(f"cpus_per_trial must be > 0, got {self.cpus_per_trial!r}")
        if self.num_cpus and self.cpus_per_trial > self.num_cpus:
            raise ValueError(f"cpus_per_trial ({self.cpus_per_trial}) exceeds num_cpus ({self.num_cpus}): "
                             f"no trial could ever start")
        if not isinstance(self.max_retries, int) or self.max_retries < 0:
            raise ValueError(f"max_retries must be an integer >= 0, got {self.max_retries!r}")
        if not self.stop_timeout_s > 0:
            raise ValueError(f"stop_timeout_s must be > 0, got {self.stop_timeout_s!r}")


@dataclass(frozen=True)
class ReportConfig:
    """The aggregate over seeds that ``report`` prints (rliable's statistics)."""

    reps: int = 10_000
    """Bootstrap replicates per interval, count."""
    confidence: float = 0.95
    """Coverage of the bootstrap interval, 1."""
    seed: int = 0
    """Seed of the bootstrap's random generator (the same seed prints the same intervals)."""

    def __post_init__(self) -> None:
        if not isinstance(self.reps, int) or self.reps <= 0:
            raise ValueError(f"reps must be an integer > 0, got {self.reps!r}")
        if not 0.0 < self.confidence < 1.0:
            raise ValueError(f"confidence must lie in (0, 1), got {self.confidence!r}")

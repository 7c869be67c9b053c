"""`fcservice bench`: what the control step, the simulator and the MAVLink loop cost (issue 7).

Each section measures one family of figures and returns plain numbers; a figure that cannot be
measured (a piece not built, a peer not installed, a MAVLink run skipped by ``--quick``) is
``None`` with its reason under ``unavailable``, never a guess. Progress goes to stderr; the
result is a markdown table, or with ``--json`` one JSON object whose top-level keys are:

    control_step_us          {law: {median, p99, cpu_median}}: FlightController.update, one
                             vehicle, torque output (all six subsystem laws + the cascade)
    batch_ns_per_run_step    {law: {N: ns}}: the same update over N independent runs, per run
    fractional_us            {oustaloup | grunwald_letnikov: {L: µs}}: one sample over the three
                             attitude subsystems; L = memory (GL) or samples already run (Oustaloup)
    physics_step_us          {simulator_step, simulator_step_thesis, autopilot_physics_step} (+ _cpu)
    sim_realtime_factor      {law: simulated s / wall s} of `fcservice.evaluation.sim.simulate`
    sim_realtime_factor_cpu  the same per CPU second of this process (waits for a core left out)
    sim_time_share           {control, plant_and_loop}: where the in-process run's time goes
    lockstep_realtime_factor scenario s / wall s of `fcservice run` against `fcplant --lockstep`
    lockstep_round_trip_ms   {median, p99}: wall time per control period in lockstep
    lockstep_period_split_ms {service, plant, transport}: medians of where a lockstep period goes
    startup_s                {import_control, warm_up, warm_up_plant}: in a fresh process, importing the
                             controller library, `cascade.warm_up` (every law's kernels from numba's
                             cache) and `plant.warm_up.warm_up` (the plant's); {python, fcservice_help,
                             fcplant_help} (+ _cpu): medians of a fresh `python -c pass`,
                             `fcservice --help` and `fcplant --help` run to their end
    mavlink_ping_pong_us     {median, p99}: one ODOMETRY → SET_ATTITUDE_TARGET exchange between two
                             bare Python processes over UDP (pymavlink, blocking sockets, no work)
    lockstep_floor_realtime_factor  the control period / that median: the lockstep factor two Python
                             processes could reach over UDP with zero cost for control and physics
    loop_jitter_ms           {rate: {p50, p99, max, late_ticks}}: real-time control period − nominal
    latency_ms               {rate: {p50, p99}}: ODOMETRY sent → next setpoint received, plant clock
    latency_split_ms         {rate: {service, transport}}: medians of that latency's two parts
    cpu_percent              {rate: {service, plant}}: CPU time / wall time of each process
    cpu_us_per_period        {lockstep | rate: {service, plant}}: CPU µs per control period while
                             the scenario flew
    mavlink_notes            {lockstep | rate: text} where a flight did not end in time
    mavlink_scenario_attempts {lockstep | rate: n}: the figures above are of the last attempt
    rss_growth_mb            {in_process_sim, service_realtime}: service_realtime from after start-up to
                             the end of the 250 Hz real-time flight (--memory-minutes, 10 by default)
    peers                    rotorpy's SE3Control.update and simulate, and our ratios to them
    campaign                 {run_step_us, cpu_step_us, run_step_load {law: {runs: µs | load}},
                             workers {wall_s_1, wall_s_2, speedup, load_1, load_2},
                             projection {runs, wall_s, realtime_factor, projected_8000_runs_min, load}}:
                             the batched campaign path (`fcservice.campaign.bench`); needs the
                             [campaign] extra; ``--section campaign`` runs it alone
    targets                  {figure: target}; unavailable {figure: reason}; meta (machine, run)

Benchmarks are not tests: the figures are medians from one run on a noisy shared machine, so
`docs/performance.md` quotes them with the command that produced them.
"""

from fcservice.bench.common import TARGETS, BenchSettings
from fcservice.bench.report import configure, format_markdown, measure, run

__all__ = ["BenchSettings", "TARGETS", "configure", "format_markdown", "measure", "run"]

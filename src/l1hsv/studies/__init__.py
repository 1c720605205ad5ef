"""Studies over many runs of the closed loop: Monte Carlo campaigns (:mod:`.campaign`), the
time-delay margin by simulation (:mod:`.delay_margin`) and their report (:mod:`.report`)."""

from l1hsv.studies.campaign import (
    Campaign,
    Dispersion,
    RunTable,
    campaign_from_dict,
    delay_margin_table,
    load_campaign,
    run_campaign,
    run_one,
)
from l1hsv.studies.delay_margin import (
    Bisection,
    DelayMarginSpec,
    bisect_delay,
    control_hf_rms,
    search_point,
    with_adaptation_gain,
)
from l1hsv.studies.report import summary, wilson_interval, write_report

__all__ = ["Bisection", "Campaign", "DelayMarginSpec", "Dispersion", "RunTable",
           "bisect_delay", "campaign_from_dict", "control_hf_rms", "delay_margin_table",
           "load_campaign", "run_campaign", "run_one", "search_point", "summary",
           "wilson_interval", "with_adaptation_gain", "write_report"]

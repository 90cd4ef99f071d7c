# The paper's one-sided MDR test on the Madgwick MARG filter: alpha = 1 iff mean|m| < T_m and mean I < T_I.
# With mdr_paper_t_m / mdr_paper_t_i_deg null the bounds are the band's upper edges
# (m_ref + mdr_t_m, I_ref + mdr_t_i_deg).
defaults:
  - default
mdr_mode: paper
mdr_hold_s: 2.0

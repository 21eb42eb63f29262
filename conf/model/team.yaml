# The additive team GP (reward=egr_team): one model of G over the joint state, G ~ sum_i f(s_i)
# + noise with f shared by every rover, fitted centrally on a reservoir of steps (Titsias'
# collapsed bound) with 64 shared inducing inputs. egr_gp.models.TeamGPConfig (registered as
# team_schema), whose defaults are not restated here. Per-rover rewards (reward=egr) refuse it.
defaults:
  - team_schema

"""What a person looks at: the BEV plan figure, the sample figure, episode frames and the Markdown
report built from the evaluation's JSON, all in one palette (`colours`).

May import: numpy, matplotlib, PIL, cogad.sim, cogad.dataset, cogad.model (PlanOutput), cogad.safety.
"""

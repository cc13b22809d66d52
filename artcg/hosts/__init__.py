"""The hosts: the artcg command, the browser explorer's server and page, the experiment, the activity log and previews."""

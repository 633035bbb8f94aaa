-- A results database written by vgpa at commit fad597a (schema version 1, before issue 14):
-- its Store made one finished vgpa run with an epoch, an episode and an option, and two
-- finished evaluations on scenarios/test; dumped with sqlite3's iterdump. Tests load it to
-- check that today's vgpa migrates such a database rather than misreading it.
BEGIN TRANSACTION;
CREATE TABLE episodes (
	id INTEGER NOT NULL, 
	run_id INTEGER NOT NULL, 
	epoch INTEGER NOT NULL, 
	episode INTEGER NOT NULL, 
	scenario_id VARCHAR(128) NOT NULL, 
	level VARCHAR(16) NOT NULL, 
	vision_guided BOOLEAN NOT NULL, 
	success INTEGER NOT NULL, 
	failure_reason VARCHAR(32), 
	steps INTEGER NOT NULL, 
	n_options INTEGER NOT NULL, 
	created_at DATETIME NOT NULL, 
	PRIMARY KEY (id), 
	CONSTRAINT uq_episodes_run_episode UNIQUE (run_id, episode), 
	FOREIGN KEY(run_id) REFERENCES runs (id) ON DELETE CASCADE
);
INSERT INTO "episodes" VALUES(1,1,1,0,'train-slight-000','slight',1,1,NULL,20,1,'2026-12-15 04:06:48.275994');
CREATE TABLE epochs (
	id INTEGER NOT NULL, 
	run_id INTEGER NOT NULL, 
	epoch INTEGER NOT NULL, 
	high_success FLOAT NOT NULL, 
	low_success FLOAT NOT NULL, 
	vg_episodes INTEGER NOT NULL, 
	episodes_total INTEGER NOT NULL, 
	env_steps_total INTEGER NOT NULL, 
	wall_time_s FLOAT NOT NULL, 
	ema_high FLOAT, 
	alpha_push FLOAT, 
	alpha_grasp FLOAT, 
	sigma_push FLOAT, 
	sigma_grasp FLOAT, 
	gamma_push FLOAT, 
	gamma_grasp FLOAT, 
	s_push FLOAT, 
	s_grasp FLOAT, 
	extra TEXT, 
	created_at DATETIME NOT NULL, 
	PRIMARY KEY (id), 
	CONSTRAINT uq_epochs_run_epoch UNIQUE (run_id, epoch), 
	FOREIGN KEY(run_id) REFERENCES runs (id) ON DELETE CASCADE
);
INSERT INTO "epochs" VALUES(1,1,1,0.25,0.5,1,0,0,0.0,NULL,NULL,NULL,NULL,NULL,NULL,NULL,NULL,NULL,'{"observer": "noisy"}','2026-12-15 04:06:48.272484');
CREATE TABLE evaluations (
	id INTEGER NOT NULL, 
	method VARCHAR(64) NOT NULL, 
	run_id INTEGER, 
	suite VARCHAR(1024) NOT NULL, 
	perception VARCHAR(16) NOT NULL, 
	detector VARCHAR(32), 
	trials_per_scene INTEGER NOT NULL, 
	created_at DATETIME NOT NULL, 
	finished BOOLEAN NOT NULL, 
	PRIMARY KEY (id), 
	FOREIGN KEY(run_id) REFERENCES runs (id) ON DELETE SET NULL
);
INSERT INTO "evaluations" VALUES(1,'direct',NULL,'scenarios/test','state',NULL,1,'2026-12-15 04:06:48.287679',1);
INSERT INTO "evaluations" VALUES(2,'vgpa',1,'scenarios/test','camera','color',1,'2026-12-15 04:06:48.340084',1);
CREATE TABLE meta (
	"key" VARCHAR(64) NOT NULL, 
	value VARCHAR(256) NOT NULL, 
	PRIMARY KEY ("key")
);
INSERT INTO "meta" VALUES('schema_version','1');
CREATE TABLE options (
	id INTEGER NOT NULL, 
	run_id INTEGER NOT NULL, 
	episode INTEGER NOT NULL, 
	k INTEGER NOT NULL, 
	option INTEGER NOT NULL, 
	source VARCHAR(16) NOT NULL, 
	steps INTEGER NOT NULL, 
	achieved INTEGER NOT NULL, 
	PRIMARY KEY (id), 
	CONSTRAINT uq_options_run_ep_k UNIQUE (run_id, episode, k), 
	FOREIGN KEY(run_id) REFERENCES runs (id) ON DELETE CASCADE
);
INSERT INTO "options" VALUES(1,1,0,0,1,'vision',20,1);
CREATE TABLE runs (
	id INTEGER NOT NULL, 
	name VARCHAR(200) NOT NULL, 
	method VARCHAR(64) NOT NULL, 
	preset VARCHAR(64) NOT NULL, 
	status VARCHAR(16) NOT NULL, 
	config TEXT NOT NULL, 
	seed INTEGER NOT NULL, 
	code_version VARCHAR(128) NOT NULL, 
	run_dir VARCHAR(1024) NOT NULL, 
	started_at DATETIME NOT NULL, 
	finished_at DATETIME, 
	heartbeat_at DATETIME, 
	epochs_done INTEGER NOT NULL, 
	episodes_done INTEGER NOT NULL, 
	env_steps INTEGER NOT NULL, 
	PRIMARY KEY (id), 
	UNIQUE (name)
);
INSERT INTO "runs" VALUES(1,'vgpa-smoke-s0-20261201T000000','vgpa','smoke','FINISHED','{"epochs": 2, "method": "vgpa", "paes": true, "vision_guidance": true}',0,'0.1.0','runs/vgpa-smoke-s0-20261201T000000','2026-12-15 04:06:48.260722','2026-12-15 04:06:48.285660','2026-12-15 04:06:48.285651',0,0,0);
CREATE TABLE trials (
	id INTEGER NOT NULL, 
	evaluation_id INTEGER NOT NULL, 
	scenario_id VARCHAR(128) NOT NULL, 
	level VARCHAR(16) NOT NULL, 
	trial INTEGER NOT NULL, 
	success INTEGER NOT NULL, 
	failure_reason VARCHAR(32), 
	harvest_time_s FLOAT NOT NULL, 
	sim_time_s FLOAT NOT NULL, 
	compute_time_s FLOAT NOT NULL, 
	steps INTEGER NOT NULL, 
	PRIMARY KEY (id), 
	CONSTRAINT uq_trials_eval_scene_trial UNIQUE (evaluation_id, scenario_id, trial), 
	FOREIGN KEY(evaluation_id) REFERENCES evaluations (id) ON DELETE CASCADE
);
INSERT INTO "trials" VALUES(1,1,'test-slight-000','slight',0,1,NULL,3.0,2.5,0.5,60);
INSERT INTO "trials" VALUES(2,1,'test-moderate-000','moderate',0,0,'swallowed_obstacle',3.0,2.5,0.5,60);
INSERT INTO "trials" VALUES(3,1,'test-dense-000','dense',0,0,'swallowed_obstacle',3.0,2.5,0.5,60);
INSERT INTO "trials" VALUES(4,2,'test-slight-000','slight',0,1,NULL,4.0,3.0,1.0,72);
CREATE INDEX ix_runs_method ON runs (method);
CREATE INDEX ix_epochs_run_id ON epochs (run_id);
CREATE INDEX ix_episodes_run_id ON episodes (run_id);
CREATE INDEX ix_options_run_id ON options (run_id);
CREATE INDEX ix_evaluations_method ON evaluations (method);
CREATE INDEX ix_trials_evaluation_id ON trials (evaluation_id);
COMMIT;

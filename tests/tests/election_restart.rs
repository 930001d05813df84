//! A robot's election state across a restart, with real processes on loopback Zenoh:
//! `swarm-sim serve` with robots 1 and 2 and their `swarm-agent`s, of a swarm of three: the test
//! itself speaks as robot 3, which has no body. A robot that has voted is killed and restarted while robot 3 asks for its vote in the
//! same term: with its state directory it refuses (it voted already); with the directory erased
//! it waits out its amnesia wait first and still refuses; either way no term has two masters and
//! the task completes. And the vote is on disk before it leaves: an agent made to abort right
//! after the write that records its vote has the vote in its file and sent none.

use std::collections::{BTreeMap, BTreeSet};
use std::os::unix::process::ExitStatusExt;
use std::time::Duration;

use swarm_protocols::bus::zenoh::{ZenohBus, ZenohConfig};
use swarm_protocols::{
    decode_on_key, Bus, MessageCounter, Pattern, Point2, Received, RobotId, Stamp, Subscriber, SwarmMessage, SwarmName,
    Task, Topic,
};
use swarm_tests::swarm::Swarm;

const BUS_PEER: &str = env!("CARGO_BIN_EXE_bus-peer");
/// Sim seconds the run may take in all.
const DURATION_S: f64 = 60.0;
/// The default arena's target (sim/worlds/default.toml).
const TARGET: Point2 = Point2 { x: 0.45, y: 0.2 };
/// The robot the test speaks as.
const ROGUE: u32 = 3;

/// Robot 3's `task` for `term`, as robot 3 would send it.
fn candidacy(counter: &mut MessageCounter, term: u64) -> Vec<u8> {
    let task = Task {
        robot_id: RobotId(ROGUE),
        incarnation: counter.incarnation(),
        message_id: counter.next_id(),
        term,
        stamp: Stamp::now_wall_clock(),
        object: TARGET,
    };
    SwarmMessage::Task(task).encode().expect("a valid task")
}

/// What the test saw on the task keys.
#[derive(Debug, Default)]
struct Seen {
    /// Senders of `path_following`, per term.
    commanders: BTreeMap<u64, BTreeSet<u32>>,
    /// (voter, term, candidate, granted), in order.
    votes: Vec<(u32, u64, u32, bool)>,
    /// The master and term of the first `task_done`.
    done: Option<(u32, u64)>,
}

impl Seen {
    fn note(&mut self, message: &SwarmMessage) {
        match message {
            SwarmMessage::PathFollowing(m) => {
                self.commanders.entry(m.term).or_default().insert(m.robot_id.0);
            }
            SwarmMessage::TaskVote(m) => self.votes.push((m.robot_id.0, m.term, m.candidate.0, m.granted)),
            SwarmMessage::TaskDone(m) if self.done.is_none() => self.done = Some((m.robot_id.0, m.term)),
            _ => {}
        }
    }

    fn assert_one_master_per_term(&self) {
        for (term, senders) in &self.commanders {
            assert_eq!(senders.len(), 1, "term {term} has two masters: {senders:?}");
            assert!(!senders.contains(&ROGUE), "robot 3 never commands");
        }
    }
}

/// The next task message within `timeout`, or `None`.
async fn next(tasks: &mut impl Subscriber, swarm: &SwarmName, timeout: Duration) -> Option<SwarmMessage> {
    let deadline = tokio::time::Instant::now() + timeout;
    loop {
        let sample = tokio::time::timeout_at(deadline, tasks.recv()).await.ok()??;
        if let Ok((_, Received::Swarm(message))) = decode_on_key(swarm, &sample.key, &sample.payload) {
            return Some(message);
        }
    }
}

/// Agents 1 and 2 run until one votes; it is killed at once and restarted (its state directory
/// erased first when `erase`) while robot 3 stands for the same term. Returns what was seen and
/// the restarted robot's id.
async fn vote_kill_restart(erase: bool) -> (Seen, u32, Swarm, ZenohBus) {
    let name = format!("restart{}{}", u8::from(erase), std::process::id());
    let mut swarm = Swarm::beside(BUS_PEER, &name).expect("the binaries are built");
    let key_swarm = SwarmName::new(&name).expect("valid");
    let bus = swarm.session().await.expect("bus");
    let mut tasks = bus.subscribe(&Pattern::AllTasks.key_expr(&key_swarm)).await.expect("tasks");
    // Robot 3 speaks through a session of its own.
    let config = ZenohConfig::loopback(&[], &[swarm.own_endpoint().to_owned()]);
    let rogue = ZenohBus::open(&config).await.expect("robot 3's session");
    // Robot 3 has no body: the test speaks for it on the bus.
    swarm.start_serve(DURATION_S, &["--robots", "2"]).expect("serve starts");
    for id in [1, 2] {
        swarm.start_agent(id, false).expect("agent starts");
    }
    let mut seen = Seen::default();
    let mut counter = MessageCounter::new(Stamp::now_wall_clock().as_nanos());
    let rogue_key = Topic::Task(RobotId(ROGUE)).key(&key_swarm);

    // The first granted vote: its voter dies at once, and the candidate it voted for is frozen
    // (SIGSTOP) while robot 3 campaigns, so the swarm stays in that term meanwhile.
    let (voter, candidate, term) = loop {
        let message = next(&mut tasks, &key_swarm, Duration::from_secs(60)).await.expect("a vote within a minute");
        seen.note(&message);
        if let SwarmMessage::TaskVote(v) = &message {
            if v.granted && v.robot_id.0 != v.candidate.0 {
                break (v.robot_id.0, v.candidate.0, v.term);
            }
        }
    };
    swarm.kill(&format!("agent {voter}")).expect("kill");
    swarm.signal(&format!("agent {candidate}"), libc::SIGSTOP).expect("freeze the candidate");
    eprintln!("robot {voter} voted for robot {candidate} in term {term} and was killed; robot {candidate} is frozen");
    if erase {
        std::fs::remove_dir_all(swarm.state_dir(voter)).expect("its state directory erased");
    }
    // Robot 3 stands for the same term while the voter comes back.
    rogue.publish(&rogue_key, candidacy(&mut counter, term)).await.expect("publish");
    swarm.start_agent(voter, false).expect("the voter restarts");
    if erase {
        swarm
            .wait_line(&format!("agent {voter}"), Duration::from_secs(5), |l| l.contains("\"amnesia_wait\""))
            .expect("the restarted robot says it waits");
    }
    // Ask it again and again for 0.8 s of wall time (less than its own election timeout),
    // collecting its answers; then the candidate goes on.
    let asking_until = tokio::time::Instant::now() + Duration::from_millis(800);
    let mut ask = tokio::time::interval(Duration::from_millis(100));
    while tokio::time::Instant::now() < asking_until {
        tokio::select! {
            _ = ask.tick() => rogue.publish(&rogue_key, candidacy(&mut counter, term)).await.expect("publish"),
            message = next(&mut tasks, &key_swarm, Duration::from_millis(100)) => {
                if let Some(message) = message {
                    seen.note(&message);
                }
            }
        }
    }
    swarm.signal(&format!("agent {candidate}"), libc::SIGCONT).expect("thaw the candidate");
    // Then the task runs to its end.
    let mut last = std::collections::VecDeque::new();
    while seen.done.is_none() {
        let Some(message) = next(&mut tasks, &key_swarm, Duration::from_secs(60)).await else {
            panic!("the task did not complete: {seen:?}; the last messages: {last:?}");
        };
        seen.note(&message);
        if last.len() == 12 {
            last.pop_front();
        }
        last.push_back(format!("{:?}", message).chars().take(300).collect::<String>());
    }
    let _ = rogue.close().await;
    (seen, voter, swarm, bus)
}

/// The restarted voter answered robot 3's requests in the term it had voted in, refusing every
/// one, and no term had two masters.
fn assert_refused_in_its_voting_term(seen: &Seen, voter: u32) {
    let (_, term, _, _) = *seen.votes.iter().find(|(v, _, c, g)| *v == voter && *g && *c != ROGUE).expect("its vote");
    let answers: Vec<bool> =
        seen.votes.iter().filter(|(v, t, c, _)| *v == voter && *t == term && *c == ROGUE).map(|(.., g)| *g).collect();
    eprintln!("robot {voter}'s answers to robot 3 in term {term}: {answers:?}; commanders {:?}", seen.commanders);
    assert!(answers.len() >= 3, "the restarted robot answered robot 3: {answers:?}");
    assert!(answers.iter().all(|granted| !granted), "it voted twice in term {term}");
    seen.assert_one_master_per_term();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_voter_restarted_with_its_state_refuses_a_second_candidate_of_the_same_term() {
    let (seen, voter, mut swarm, bus) = vote_kill_restart(false).await;
    assert_refused_in_its_voting_term(&seen, voter);
    let (master, _) = seen.done.expect("done");
    let summary = swarm.stop(&format!("agent {master}")).expect("stops cleanly");
    assert_eq!(summary["task"]["done"], true, "{summary}");
    let _ = bus.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_voter_restarted_without_its_state_waits_refuses_and_the_swarm_finishes() {
    let (seen, voter, mut swarm, bus) = vote_kill_restart(true).await;
    assert_refused_in_its_voting_term(&seen, voter);
    for id in [1, 2] {
        let summary = swarm.stop(&format!("agent {id}")).expect("stops cleanly");
        assert_eq!(summary["task"]["done"], true, "robot {id}: {summary}");
    }
    let _ = bus.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_vote_is_on_disk_before_it_leaves() {
    let name = format!("votewrite{}", std::process::id());
    let mut swarm = Swarm::beside(BUS_PEER, &name).expect("the binaries are built");
    let key_swarm = SwarmName::new(&name).expect("valid");
    let bus = swarm.session().await.expect("bus");
    let mut tasks = bus.subscribe(&Pattern::AllTasks.key_expr(&key_swarm)).await.expect("tasks");
    swarm.start_serve(DURATION_S, &["--robots", "2"]).expect("serve starts");
    let config = swarm.repo_file("config/agent-task.example.toml");
    swarm.start_agent_args(2, false, &config, &["--abort-after-vote-write"]).expect("agent starts");
    // The test stands as robot 3 until robot 2 votes, which aborts it right after the write.
    let mut counter = MessageCounter::new(Stamp::now_wall_clock().as_nanos());
    let rogue_key = Topic::Task(RobotId(ROGUE)).key(&key_swarm);
    let mut seen = Seen::default();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    while swarm.running("agent 2") {
        assert!(tokio::time::Instant::now() < deadline, "robot 2 never voted");
        bus.publish(&rogue_key, candidacy(&mut counter, 1)).await.expect("publish");
        while let Some(message) = next(&mut tasks, &key_swarm, Duration::from_millis(100)).await {
            seen.note(&message);
        }
    }
    let status = swarm.wait_exit("agent 2", Duration::from_secs(5)).expect("it exited");
    assert_eq!(status.signal(), Some(libc::SIGABRT), "aborted right after the write: {status}");
    // Whatever was in flight has arrived by now.
    while let Some(message) = next(&mut tasks, &key_swarm, Duration::from_millis(500)).await {
        seen.note(&message);
    }
    assert!(seen.votes.iter().all(|(voter, ..)| *voter != 2), "a vote left before the write: {:?}", seen.votes);
    let path = swarm.state_dir(2).join("task-state.json");
    let state: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).expect("the state file")).expect("JSON");
    eprintln!("{}: {state}", path.display());
    assert_eq!((state["term"].as_u64(), state["voted_for"].as_u64()), (Some(1), Some(u64::from(ROGUE))), "{state}");
    let _ = bus.close().await;
}

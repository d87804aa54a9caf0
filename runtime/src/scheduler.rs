//! Task prioritisation (paper section 3.3): tags, categories, and the pick.
//!
//! Each candidate task (a non-empty queue, or a source's pump) is tagged for the asking
//! processor with one preference class (`P`, `S` or `~P`) and the location tags of its chunk
//! (`N`, `G`, `O`, `C`, `T`). It falls into the first category of that processor kind's list
//! whose terms it satisfies, or into an implicit last category; the best category wins and
//! ties go to the larger workload (then the lower kernel index and chunk id, so that a given
//! situation always yields the same pick). Constraints that no ordering can express (no
//! implementation for the processor, a serial kernel already running) are filtered out by the
//! engine before candidates reach [`pick`].

use crate::cache::Residency;
use outcore_kernel_api::{KernelSpec, Preference, ProcessorKind};

/// A processor asking for work.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ProcessorId {
    /// CPU or GPU.
    pub kind: ProcessorKind,
    /// Index among the processors of that kind.
    pub index: u32,
}

/// Preference class of a task for a processor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Class {
    /// Preferred, batch at least the efficient minimum.
    P,
    /// Preferred, batch below the efficient minimum.
    S,
    /// Not preferred.
    NotP,
}

/// A location tag.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Location {
    /// No static data needed.
    N,
    /// On the asking GPU (for a CPU: on any GPU).
    G,
    /// On a GPU other than the asking one.
    O,
    /// In RAM.
    C,
    /// Being read into RAM.
    T,
}

/// The tags of one candidate for one processor.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Tags {
    /// Preference class.
    pub class: Class,
    /// N.
    pub n: bool,
    /// G.
    pub g: bool,
    /// O.
    pub o: bool,
    /// C.
    pub c: bool,
    /// T.
    pub t: bool,
}

impl Tags {
    /// Tags a task of `items` items of a kernel with `spec`, whose chunk has `residency`
    /// (`None`: no static data), for processor `p`. A source pump has no batch (`items`
    /// is `None`) and counts as large enough.
    pub fn of(
        spec: &KernelSpec,
        items: Option<u64>,
        residency: Option<Residency>,
        p: ProcessorId,
    ) -> Tags {
        let preferred = match spec.preference {
            Preference::None => true,
            Preference::Cpu => p.kind == ProcessorKind::Cpu,
            Preference::Gpu => p.kind == ProcessorKind::Gpu,
        };
        let min = match p.kind {
            ProcessorKind::Cpu => spec.min_batch_cpu,
            ProcessorKind::Gpu => spec.min_batch_gpu,
        } as u64;
        let class = match (preferred, items) {
            (false, _) => Class::NotP,
            (true, Some(n)) if n < min => Class::S,
            (true, _) => Class::P,
        };
        let r = residency.unwrap_or_default();
        let (g, o) = match (p.kind, r.gpu) {
            (_, None) => (false, false),
            (ProcessorKind::Cpu, Some(_)) => (true, false),
            (ProcessorKind::Gpu, Some(d)) => (d == p.index, d != p.index),
        };
        Tags {
            class,
            n: residency.is_none(),
            g,
            o,
            c: r.ram,
            t: r.loading,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Term {
    Class(Class),
    Loc(Location, bool),
}

/// One category: a conjunction of terms such as `P&C`, `S&T&!G` or `~P`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Category {
    text: String,
    terms: Vec<Term>,
}

impl Category {
    /// Parses `P`, `S` or `~P` and location tags `N G O C T`, each optionally negated with
    /// `!`, joined by `&`.
    pub fn parse(text: &str) -> Result<Category, String> {
        let mut terms = Vec::new();
        let mut classes = 0;
        for raw in text.split('&') {
            let t = raw.trim();
            let term = match t {
                "P" => Term::Class(Class::P),
                "S" => Term::Class(Class::S),
                "~P" => Term::Class(Class::NotP),
                _ => {
                    let (neg, name) = t.strip_prefix('!').map_or((false, t), |r| (true, r));
                    let loc = match name {
                        "N" => Location::N,
                        "G" => Location::G,
                        "O" => Location::O,
                        "C" => Location::C,
                        "T" => Location::T,
                        _ => {
                            return Err(format!(
                                "{text:?}: unknown term {t:?} (expected P, S, ~P, or N G O C T optionally negated with !)"
                            ))
                        }
                    };
                    Term::Loc(loc, !neg)
                }
            };
            if matches!(term, Term::Class(_)) {
                classes += 1;
            }
            terms.push(term);
        }
        if classes > 1 {
            return Err(format!("{text:?}: more than one of P, S, ~P"));
        }
        Ok(Category {
            text: text.to_owned(),
            terms,
        })
    }

    /// The category as written in the config.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// True when `tags` satisfy every term.
    pub fn matches(&self, tags: &Tags) -> bool {
        self.terms.iter().all(|term| match *term {
            Term::Class(c) => tags.class == c,
            Term::Loc(loc, want) => {
                let has = match loc {
                    Location::N => tags.n,
                    Location::G => tags.g,
                    Location::O => tags.o,
                    Location::C => tags.c,
                    Location::T => tags.t,
                };
                has == want
            }
        })
    }
}

/// Index of the first category `tags` match, or `table.len()` for the implicit last one.
pub fn categorize(table: &[Category], tags: &Tags) -> usize {
    table
        .iter()
        .position(|c| c.matches(tags))
        .unwrap_or(table.len())
}

/// A category list with the category of every possible tag combination worked out ahead,
/// so that [`CategoryIndex::categorize`] is one lookup where [`categorize`] tries the list's
/// categories in turn (the scheduler categorizes every queue on every pick).
#[derive(Clone, Debug)]
pub struct CategoryIndex {
    of: Vec<u16>,
}

impl CategoryIndex {
    /// The index of `table` (at most `u16::MAX` categories).
    pub fn new(table: &[Category]) -> CategoryIndex {
        let of = (0..COMBINATIONS)
            .map(|i| {
                let c = categorize(table, &tags_of_index(i));
                u16::try_from(c).expect("a category list of at most 65535 entries")
            })
            .collect();
        CategoryIndex { of }
    }

    /// What [`categorize`] says for `tags` on this index's list.
    #[inline]
    pub fn categorize(&self, tags: &Tags) -> usize {
        self.of[index_of_tags(tags)] as usize
    }
}

/// Tag combinations: three classes times five location flags.
const COMBINATIONS: usize = 3 << 5;

fn index_of_tags(t: &Tags) -> usize {
    let class = match t.class {
        Class::P => 0,
        Class::S => 1,
        Class::NotP => 2,
    };
    class << 5
        | usize::from(t.n) << 4
        | usize::from(t.g) << 3
        | usize::from(t.o) << 2
        | usize::from(t.c) << 1
        | usize::from(t.t)
}

fn tags_of_index(i: usize) -> Tags {
    Tags {
        class: [Class::P, Class::S, Class::NotP][i >> 5],
        n: i & 16 != 0,
        g: i & 8 != 0,
        o: i & 4 != 0,
        c: i & 2 != 0,
        t: i & 1 != 0,
    }
}

/// Constraints no category ordering can express: a kernel without an implementation for
/// `kind` is never given to it, and a serial kernel already running is not given again.
pub fn eligible(spec: &KernelSpec, kind: ProcessorKind, running: usize) -> bool {
    let implemented = match kind {
        ProcessorKind::Cpu => spec.processors.cpu,
        ProcessorKind::Gpu => spec.processors.gpu,
    };
    implemented && !(spec.serial && running > 0)
}

/// A schedulable task, as the engine presents it to [`pick`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Candidate {
    /// Kernel index.
    pub kernel: usize,
    /// Chunk id, `None` for no static data.
    pub chunk: Option<u32>,
    /// Queued items (0 for a pump).
    pub items: u64,
    /// True for a source pump.
    pub pump: bool,
    /// The candidate's tags for the asking processor.
    pub tags: Tags,
    /// Secondary order inside a category, before the workload: a small batch whose chunk
    /// must be read gets its place in the read sweep ([`Sweep::rank`]); everything else 0.
    pub sweep: u32,
}

/// Which absent chunk to read first when the queues that need one are all small.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ReadOrder {
    /// The one with the most queued items (the paper's tie rule).
    Largest,
    /// The next one in chunk-id order from the last read, reversing at the ends like a disk
    /// elevator. Chunk ids follow the partition's spatial order, so a pass carries a ray
    /// through every cell it crosses in the pass's direction instead of one per read.
    #[default]
    Sweep,
}

/// The position of the read sweep: the last chunk read and the direction of travel.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Sweep {
    at: u32,
    down: bool,
}

impl Sweep {
    /// How far the sweep travels from where it is to reach `chunk` (of `chunks`): ahead in
    /// its direction first, then back the other way after the turn.
    pub fn rank(&self, chunk: u32, chunks: u32) -> u32 {
        let last = chunks.saturating_sub(1);
        match self.down {
            false if chunk >= self.at => chunk - self.at,
            false => (last - self.at) + (last - chunk),
            true if chunk <= self.at => self.at - chunk,
            true => self.at + chunk,
        }
    }

    /// Moves the sweep to `chunk`, turning if that lies behind it.
    pub fn visit(&mut self, chunk: u32) {
        if chunk != self.at {
            self.down = chunk < self.at;
        }
        self.at = chunk;
    }
}

/// The best candidate and its category index.
pub fn pick(table: &[Category], candidates: &[Candidate]) -> Option<(usize, usize)> {
    pick_indexed(&CategoryIndex::new(table), candidates)
}

/// [`pick`] with the category list's [`CategoryIndex`].
pub fn pick_indexed(index: &CategoryIndex, candidates: &[Candidate]) -> Option<(usize, usize)> {
    candidates
        .iter()
        .enumerate()
        .map(|(i, c)| (i, index.categorize(&c.tags)))
        .min_by_key(|&(i, cat)| {
            let c = &candidates[i];
            (
                cat,
                c.sweep,
                std::cmp::Reverse(c.items),
                c.kernel,
                c.chunk.unwrap_or(u32::MAX),
            )
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_category_index_agrees_with_the_list_on_every_tag_combination() {
        let custom = table(&["S&T&!G", "~P", "P&!C&!T", "N"]);
        let lists = [table(TABLE1_CPU), table(TABLE1_GPU), custom, Vec::new()];
        for list in &lists {
            let index = CategoryIndex::new(list);
            for i in 0..COMBINATIONS {
                let tags = tags_of_index(i);
                assert_eq!(index_of_tags(&tags), i);
                assert_eq!(index.categorize(&tags), categorize(list, &tags), "{tags:?}");
            }
        }
    }
    use crate::pipeline::{TABLE1_CPU, TABLE1_GPU};
    use outcore_kernel_api::ProcessorSet;

    fn table(t: &[&str]) -> Vec<Category> {
        t.iter().map(|c| Category::parse(c).unwrap()).collect()
    }

    /// Every physically possible situation of one task for processor `p`: preference
    /// (preferred big, preferred small, not preferred) x chunk location.
    fn situations(p: ProcessorId) -> Vec<(String, Tags)> {
        let other = if p.kind == ProcessorKind::Cpu {
            ProcessorKind::Gpu
        } else {
            ProcessorKind::Cpu
        };
        let mut out = Vec::new();
        for (pname, pref, items) in [("P", p.kind, 100u64), ("S", p.kind, 1), ("~P", other, 100)] {
            let mut spec = KernelSpec::new(8);
            spec.processors = ProcessorSet::BOTH;
            spec.preference = if pref == ProcessorKind::Cpu {
                Preference::Cpu
            } else {
                Preference::Gpu
            };
            spec.min_batch_cpu = 10;
            spec.min_batch_gpu = 10;
            out.push((
                format!("{pname} no data"),
                Tags::of(&spec, Some(items), None, p),
            ));
            for (ram, loading) in [(false, false), (true, false), (false, true)] {
                for gpu in [None, Some(p.index), Some(p.index + 1)] {
                    let r = Residency { ram, loading, gpu };
                    out.push((
                        format!("{pname} {r:?}"),
                        Tags::of(&spec, Some(items), Some(r), p),
                    ));
                }
            }
        }
        out
    }

    fn check_every_category_can_win(t: &[&str], p: ProcessorId) {
        let table = table(t);
        let all = situations(p);
        for (i, cat) in table.iter().enumerate() {
            let Some((name, tags)) = all.iter().find(|(_, tags)| categorize(&table, tags) == i)
            else {
                panic!(
                    "{:?} category {i} {:?} can never be the first match",
                    p.kind,
                    cat.text()
                );
            };
            // The target has the smallest workload; every other situation that falls into a
            // later category gets a larger one, so only the category order can pick the target.
            let mut candidates = vec![Candidate {
                kernel: 0,
                chunk: Some(0),
                items: 1,
                pump: false,
                tags: *tags,
                sweep: 0,
            }];
            for (j, (_, other)) in all.iter().enumerate() {
                if categorize(&table, other) > i {
                    candidates.push(Candidate {
                        kernel: 1,
                        chunk: Some(j as u32),
                        items: 1000,
                        pump: false,
                        tags: *other,
                        sweep: 0,
                    });
                }
            }
            let (picked, category) = pick(&table, &candidates).unwrap();
            assert_eq!(
                (picked, category),
                (0, i),
                "{:?} {:?}: situation {name}",
                p.kind,
                cat.text()
            );
        }
    }

    #[test]
    fn every_cpu_category_wins_its_situation() {
        check_every_category_can_win(
            TABLE1_CPU,
            ProcessorId {
                kind: ProcessorKind::Cpu,
                index: 0,
            },
        );
    }

    #[test]
    fn every_gpu_category_wins_its_situation() {
        check_every_category_can_win(
            TABLE1_GPU,
            ProcessorId {
                kind: ProcessorKind::Gpu,
                index: 0,
            },
        );
    }

    #[test]
    fn ties_go_to_the_larger_workload() {
        let table = table(TABLE1_CPU);
        let p = ProcessorId {
            kind: ProcessorKind::Cpu,
            index: 0,
        };
        let tags = Tags::of(
            &KernelSpec::new(8),
            Some(5),
            Some(Residency {
                ram: true,
                ..Default::default()
            }),
            p,
        );
        let c = |chunk, items| Candidate {
            kernel: 0,
            chunk: Some(chunk),
            items,
            pump: false,
            tags,
            sweep: 0,
        };
        assert_eq!(pick(&table, &[c(0, 5), c(1, 50), c(2, 7)]), Some((1, 0)));
    }

    #[test]
    fn the_sweep_serves_what_lies_ahead_then_turns() {
        let pending = [2u32, 7, 9, 3];
        let mut sweep = Sweep::default();
        sweep.visit(5);
        let mut order = Vec::new();
        let mut left = pending.to_vec();
        while let Some(i) = (0..left.len()).min_by_key(|&i| sweep.rank(left[i], 10)) {
            let c = left.swap_remove(i);
            sweep.visit(c);
            order.push(c);
        }
        assert_eq!(order, [7, 9, 3, 2]);
        // Going down from 2: 2 itself, then those below, then the rest in the order the
        // climb after the turn reaches them.
        let ranks: Vec<u32> = (0..10).map(|c| sweep.rank(c, 10)).collect();
        assert_eq!(ranks, [2, 1, 0, 5, 6, 7, 8, 9, 10, 11]);
        // At the top it turns as well.
        sweep.visit(9);
        assert_eq!(sweep.rank(9, 10), 0);
        assert!(sweep.rank(8, 10) < sweep.rank(0, 10));
    }

    #[test]
    fn ineligible_tasks_are_never_offered() {
        let mut gpu_only = KernelSpec::new(8);
        gpu_only.processors = ProcessorSet::GPU;
        assert!(!eligible(&gpu_only, ProcessorKind::Cpu, 0));
        assert!(eligible(&gpu_only, ProcessorKind::Gpu, 0));
        let serial = KernelSpec::new(8).serial();
        assert!(eligible(&serial, ProcessorKind::Cpu, 0));
        assert!(!eligible(&serial, ProcessorKind::Cpu, 1));
        assert!(eligible(&KernelSpec::new(8), ProcessorKind::Cpu, 3));
    }

    #[test]
    fn parse_rejects_nonsense() {
        assert!(Category::parse("P&X").is_err());
        assert!(Category::parse("P&S").is_err());
        assert!(Category::parse("~P&!T").is_ok());
    }
}
